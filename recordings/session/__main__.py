"""``python -m recordings.session`` (recordings.commands.session); exit codes 0, 2 (bad input), 130 (interrupted)."""

import sys

from camnet.errors import run_cli
from recordings.commands.session import main
from recordings.commands.options import sigterm_as_interrupt

sigterm_as_interrupt()
sys.exit(run_cli(main))
