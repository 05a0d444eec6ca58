"""experiments.watchdog: a stalled phase ends the process with its name, every thread's stack and
exit code 3; a phase that keeps beating runs to its end."""

import os
import subprocess
import sys
import textwrap
import time

import pytest

from experiments import watchdog
from experiments.config import resolve

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _run(body: str, timeout: float = 60):
    code = "import time\nfrom experiments import watchdog\n" + textwrap.dedent(body)
    t0 = time.monotonic()
    got = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=timeout
    )
    return got, time.monotonic() - t0


def test_a_stalled_phase_exits_with_its_name_and_every_stack():
    got, seconds = _run("""
        with watchdog.Watchdog("demo", 1.0):
            with watchdog.phase("final evaluation"):
                time.sleep(60)  # no beat: a stall
    """)
    assert got.returncode == watchdog.EXIT_STALLED, got.stderr
    assert seconds < 30
    assert "final evaluation: started" in got.stdout
    assert "no progress in phase 'final evaluation'" in got.stderr
    assert 'File "<string>"' in got.stderr and "Thread" in got.stderr  # faulthandler's stacks
    last = got.stderr.strip().splitlines()[-1]
    assert last.startswith("error: demo stalled in phase 'final evaluation'")


def test_a_command_ended_from_outside_writes_every_stack():
    """SIGTERM (``timeout``) while a phase sleeps: every thread's stack, then the default end."""
    code = (
        "import time\nfrom experiments import watchdog\n"
        "with watchdog.Watchdog('demo', None):\n"
        "    with watchdog.phase('training'):\n"
        # One line: SIGTERM may come before the sleep starts, and the stack names the same line.
        "        print('ready', flush=True); time.sleep(60)\n"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stdout.readline().strip() == "training: started"
    assert proc.stdout.readline().strip() == "ready"
    proc.terminate()
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == -15, err
    assert 'File "<string>", line 5 in <module>' in err  # the phase's line, where SIGTERM found it


def test_beats_keep_a_long_phase_alive_and_phases_say_how_long_they_took():
    got, _ = _run("""
        with watchdog.Watchdog("demo", 1.0):
            with watchdog.phase("training"):
                for _ in range(12):
                    time.sleep(0.25)
                    watchdog.beat()
            with watchdog.phase("summary"):
                pass
        time.sleep(2.5)  # closed: no watchdog left to fire
        print("done")
    """)
    assert got.returncode == 0, got.stderr
    assert "training: took 3." in got.stdout and "summary: took 0.0 s" in got.stdout
    assert got.stdout.strip().endswith("done")


def test_phases_outside_a_command_are_silent(capsys):
    with watchdog.phase("anything"):
        watchdog.beat()
    assert capsys.readouterr().out == ""


@pytest.mark.parametrize("bad", ["nan", "-1", "inf"])
def test_bad_stall_timeouts_are_refused(bad, tmp_path):
    with pytest.raises(ValueError, match="--stall-timeout"):
        resolve(["--stall-timeout", bad, "--out", str(tmp_path)])


def test_zero_turns_the_watchdog_off(tmp_path):
    assert watchdog.check_stall_seconds(0) is None
    assert resolve(["--stall-timeout", "0", "--out", str(tmp_path)]).stall_timeout == 0


def test_a_long_single_call_phase_gets_its_allowance():
    got, seconds = _run("""
        with watchdog.Watchdog("demo", 1.0):
            with watchdog.phase("final evaluation", allowance=2.5):
                time.sleep(2.0)  # one long call: quiet, but within 1 + 2.5 s
            with watchdog.phase("summary"):
                time.sleep(60)  # no allowance: a stall
    """)
    assert got.returncode == watchdog.EXIT_STALLED, got.stderr
    assert "final evaluation: took 2." in got.stdout
    assert "no progress in phase 'summary'" in got.stderr and seconds < 30
