"""``python -m recordings.dataset`` (recordings.commands.dataset); exit codes 0, 2 (bad input), 130 (interrupted)."""

import sys

from camnet.cli import run_command

sys.exit(run_command("recordings.commands.dataset"))
