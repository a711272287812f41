"""camnet.cli: one-line flag errors, and signals that end a command as Ctrl-C does whatever the
process inherited, except inside a block that must not be cut."""

from __future__ import annotations

import signal
import subprocess
import sys
import threading

import pytest

from camnet.cli import (OneLineParser, check_range, interrupts_deferred, nonnegative_float, number, on_stop_signals,
                        positive_float, run_command, signals_interrupt)
from camnet.errors import UserError


def test_flag_errors_are_one_line_naming_the_flag():
    p = OneLineParser(prog="cmd")
    p.add_argument("--fps", type=number(above=0, maximum=1000, unit="frames/s"))
    for text, reason in (("nan", "must be finite"), ("0", "must be > 0 (frames/s)"), ("5000", "must be <= 1000"),
                         ("x", "must be a number (frames/s)")):
        with pytest.raises(UserError) as err:
            p.parse_args(["--fps", text])
        assert str(err.value).startswith(f"--fps: {reason}") and f"got '{text}'" in str(err.value)
    with pytest.raises(UserError, match=r"^the following arguments are required: x \(see cmd --help\)$"):
        q = OneLineParser(prog="cmd")
        q.add_argument("x")
        q.parse_args([])
    with pytest.raises(UserError, match="^--margin: must be finite, got nan$"):
        check_range(float("nan"), "--margin", maximum=10)
    with pytest.raises(UserError, match="^--duration: must be > 0, got -1$"):  # a flag parsed as a plain float
        positive_float(-1.0, "--duration")
    with pytest.raises(UserError, match="^--report-every: must be finite, got inf$"):
        nonnegative_float(float("inf"), "--report-every")


def test_a_signal_inside_a_deferred_block_interrupts_when_the_block_ends():
    done = []
    with signals_interrupt():
        with pytest.raises(KeyboardInterrupt):
            with interrupts_deferred():
                with interrupts_deferred():
                    signal.raise_signal(signal.SIGTERM)
                    done.append("inner")
                done.append("outer")  # nested: raised at the outermost end
        assert done == ["inner", "outer"]
        with pytest.raises(KeyboardInterrupt) as err:  # an error meanwhile: the interrupt wins, the error kept
            with interrupts_deferred():
                signal.raise_signal(signal.SIGINT)
                raise OSError("disk full")
        assert isinstance(err.value.__context__, OSError)
        with interrupts_deferred():  # nothing left pending
            pass
        with pytest.raises(KeyboardInterrupt):
            signal.raise_signal(signal.SIGINT)  # outside: at once


def test_off_the_main_thread_a_deferred_block_is_a_plain_block():
    seen = []
    thread = threading.Thread(target=lambda: seen.append(_deferred_in_thread()))
    thread.start()
    thread.join()
    assert seen == ["ran"]


def _deferred_in_thread() -> str:
    with interrupts_deferred():
        return "ran"


def test_sigint_interrupts_even_when_the_process_started_with_it_ignored():
    """A background job of a non-interactive shell starts with SIGINT ignored; a command still ends on it."""
    code = ("import os, signal, time\n"
            "from camnet.cli import run_command\n"
            "import sys, types\n"
            "m = types.ModuleType('fake'); sys.modules['fake'] = m\n"
            "def main(argv):\n"
            "    os.kill(os.getpid(), signal.SIGINT)\n"
            "    time.sleep(30)\n"
            "m.main = main\n"
            "sys.exit(run_command('fake'))\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_IGN))
    assert (r.returncode, r.stderr) == (130, "interrupted\n")


def test_a_ctrl_c_during_the_commands_imports_is_not_lost_in_a_librarys_bare_except(tmp_path, monkeypatch, capsys):
    """OpenCV's loader runs parts of `import cv2` under a bare `except: pass`; a Ctrl-C landing there
    was swallowed and the command ran on. The command's imports run with interrupts deferred."""
    (tmp_path / "careless_command.py").write_text(
        "import signal\n"
        "try:\n"
        "    signal.raise_signal(signal.SIGINT)  # Ctrl-C while a library loads\n"
        "    sum(range(1000))\n"
        "except:  # noqa: E722\n"
        "    pass\n"
        "def main(argv):\n"
        "    return 0\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert run_command("careless_command", []) == 130
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    assert capsys.readouterr().err == "interrupted\n"


def test_a_ctrl_c_during_a_lazy_import_ends_130_not_by_sigint(tmp_path):
    """A KeyboardInterrupt escaping text an import execs (dataclasses, namedtuple) makes CPython end a
    `python -m` process by SIGINT (status -2) even after the command caught it: seen as one run in
    about 40 of recordings.synth, whose tqdm import comes just after the session is created. The
    handler lets the import finish and raises then."""
    (tmp_path / "lazy_part.py").write_text(
        "exec('import os, signal\\nos.kill(os.getpid(), signal.SIGINT)\\nsum(range(1000))')\n")
    (tmp_path / "fake_command.py").write_text(
        "import time\n"
        "def main(argv):\n"
        "    import lazy_part  # imported while the command runs\n"
        "    time.sleep(30)\n"
        "    return 0\n")
    (tmp_path / "fake_entry.py").write_text(
        "import sys\nfrom camnet.cli import run_command\nsys.exit(run_command('fake_command'))\n")
    r = subprocess.run([sys.executable, "-m", "fake_entry"], capture_output=True, text=True, timeout=60,
                       cwd=tmp_path)
    assert (r.returncode, r.stderr) == (130, "interrupted\n")


def test_a_service_stops_at_its_own_pace_and_its_handlers_are_restored():
    before = signal.getsignal(signal.SIGTERM)
    got = []
    with on_stop_signals(got.append):
        signal.raise_signal(signal.SIGTERM)
        signal.raise_signal(signal.SIGINT)
    assert got == [signal.SIGTERM, signal.SIGINT] and signal.getsignal(signal.SIGTERM) is before
