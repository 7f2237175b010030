"""A killed command leaves nothing half-written: SIGTERM runs the atomic writers' clean-up."""

import signal
import subprocess
import sys
import textwrap
import time


def test_sigterm_during_simulation_leaves_no_partial_or_temporary_file(tmp_path, tmp_path_factory):
    out = tmp_path / "seq.h5"
    # The child's stderr goes beside tmp_path (which must end empty) so that a failure shows it.
    err_path = tmp_path_factory.mktemp("stderr") / "simulate.err"
    with open(err_path, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "rgbde.cli.main", "simulate", "sequence", "--motion", "fast",
                                 "--seconds", "20", "--seed", "1", "--rgb-scale", "0.25", "--out", str(out)],
                                stdout=subprocess.DEVNULL, stderr=err)  # the child holds its own copy
    try:
        deadline = time.monotonic() + 120
        while not list(tmp_path.glob(".*seq.h5.tmp-*")):  # the writer has started (its temporary, however nested)
            assert proc.poll() is None, "the simulation ended before it could be interrupted"
            assert time.monotonic() < deadline, "no temporary file appeared"
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
        assert rc == 128 + signal.SIGTERM, f"exit status {rc}; stderr:\n{err_path.read_text()[-2000:]}"
    finally:
        if proc.poll() is None:
            proc.kill()
    assert sorted(p.name for p in tmp_path.iterdir()) == []


def test_sigterm_handled_inside_a_finaliser_still_stops_the_command():
    """Python drops an exception raised in ``__del__``; the SIGTERM must not be lost with it."""
    script = textwrap.dedent("""
        import os, signal, time
        from rgbde.cli.main import _exit_on_sigterm
        _exit_on_sigterm()

        class Dropped:
            def __del__(self):
                os.kill(os.getpid(), signal.SIGTERM)
                for _ in range(1000):  # bytecodes: the handler runs here, inside __del__
                    pass

        try:
            d = Dropped()
            del d
            time.sleep(5)
            print("ran on after SIGTERM")
        finally:
            print("cleaned up")
    """)
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert done.returncode == 128 + signal.SIGTERM, done.stderr
    assert done.stdout.split() == ["cleaned", "up"]  # the finally block ran, the rest did not
