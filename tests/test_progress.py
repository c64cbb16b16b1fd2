"""Progress output: plain lines, never a redrawn bar, when the stream is not a terminal."""

import io
import os

from dobcbf.progress import PlainProgress, progress


def test_a_pipe_gets_whole_lines_and_no_carriage_returns():
    out = io.StringIO()
    seen = list(progress(range(5), desc="sweep", unit="step", file=out, interval=0.0))
    assert seen == [0, 1, 2, 3, 4]
    lines = out.getvalue().splitlines()
    assert "\r" not in out.getvalue()
    assert lines[0].startswith("sweep: 1/5 step (20 %) after ")
    assert lines[-1].startswith("sweep: 5/5 step (100 %) done in ")
    assert len(lines) == 6  # one per update, and the closing line


def test_lines_come_at_most_once_per_interval():
    out = io.StringIO()
    bar = progress(total=1000, desc="train", unit="ep", initial=10, file=out, interval=3600.0)
    assert isinstance(bar, PlainProgress)
    for _ in range(990):
        bar.update(1)
    bar.set_postfix(ret="1.50", violations=2)
    bar.close()
    bar.close()  # idempotent
    assert len(out.getvalue().splitlines()) == 1  # only the closing line
    assert out.getvalue().startswith("train: 1000/1000 ep (100 %) done in ")
    assert out.getvalue().rstrip().endswith("ret=1.50, violations=2")


def test_a_quiet_loop_that_does_not_leave_writes_nothing():
    out = io.StringIO()
    list(progress(range(3), desc="cmake build", leave=False, file=out, interval=3600.0))
    assert out.getvalue() == ""


def test_a_terminal_gets_the_tqdm_bar():
    from tqdm import tqdm

    master, slave = os.openpty()
    with os.fdopen(slave, "w") as tty:
        bar = progress(range(3), desc="validity", file=tty)
        assert isinstance(bar, tqdm)
        assert list(bar) == [0, 1, 2]
    os.close(master)
