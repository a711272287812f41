"""``python -m recordings.synth`` (recordings.commands.synth); exit codes 0, 2 (bad input), 130 (interrupted:
Ctrl-C or SIGTERM, from the command's first import on)."""

import sys

from camnet.cli import run_command

sys.exit(run_command("recordings.commands.synth"))
