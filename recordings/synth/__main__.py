"""``python -m recordings.synth`` (recordings.commands.synth); exit codes 0, 2 (bad input), 130 (interrupted)."""

import sys

from camnet.errors import run_cli
from recordings.commands.synth import main
from recordings.commands.options import sigterm_as_interrupt

sigterm_as_interrupt()
sys.exit(run_cli(main))
