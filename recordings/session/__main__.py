"""``python -m recordings.session DIR [DIR ...]`` (recordings.commands.session)."""

import sys

from camnet.errors import run_cli
from recordings.commands.session import main

sys.exit(run_cli(main))
