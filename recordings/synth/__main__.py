"""``python -m recordings.synth ...`` (recordings.commands.synth)."""

import sys

from camnet.errors import run_cli
from recordings.commands.synth import main

sys.exit(run_cli(main))
