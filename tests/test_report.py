"""refsim.runner.report: the one printer of every long job (:class:`refsim.runner.Progress`) and a
run's own progress text; the printer's numbers (rate, ETA) are checked against a fake clock."""
import io

import pytest

from refsim.runner import Progress, format_seconds


class Clock:
    def __init__(self, *times):
        self.times = list(times)

    def __call__(self):
        return self.times.pop(0)


def printer(*times, **kw):
    stream = io.StringIO()
    p = Progress(kw.pop("what", "sweep"), kw.pop("total", 10), stream=stream, tty=kw.pop("tty", False), **kw)
    p._clock = Clock(*times)
    return p, stream


def test_rate_and_eta_come_from_the_work_done_by_this_process():
    """4 of 10 done at start (an interrupted sweep resumed), 2 more in 60 s: 2 runs/min, ETA 2 min."""
    p, out = printer(0.0, 60.0, unit="runs", start=4)
    p.update(4)                                       # the first call starts the clock
    p.event(6, "run a: done")
    line = out.getvalue().splitlines()[-1]
    assert line.startswith("[sweep 6/10 (60 %), 2 runs/min, ETA 2 min 0 s] run a: done")


def test_off_a_terminal_lines_are_throttled_but_the_last_and_the_events_always_show():
    p, out = printer(0.0, 3.0, 9.0, 11.0, 12.0, 13.0, every=10.0, total=4)
    for k in (0, 1, 2, 3):                            # at t = 0 (shown), 3, 9 (not), 11 (shown)
        p.update(k)
    p.event(3, "kept")                                # always
    p.update(4)                                       # the last: always
    lines = out.getvalue().splitlines()
    assert len(lines) == 4 and lines[2].endswith("kept") and lines[3].startswith("sweep 4/4 (100 %)")


def test_on_a_terminal_one_line_is_kept_up_to_date():
    p, out = printer(0.0, 1.0, 2.0, tty=True, total=2)
    p.update(0)
    p.update(1)
    p.update(2)
    text = out.getvalue()
    assert text.count("\r") == 3 and text.endswith("\n") and text.count("\n") == 1


def test_quiet_prints_nothing_and_a_broken_stream_stops_the_printer_not_the_job():
    p, out = printer(0.0, 1.0, quiet=True)
    p.update(1)
    p.event(2, "x")
    assert out.getvalue() == ""

    class Broken(io.StringIO):
        def write(self, s):
            raise BrokenPipeError
    b = Progress("run", stream=Broken(), tty=False)
    b.note("a")                                       # no exception
    b.event(1, "b")
    assert b.broken


@pytest.mark.parametrize("s,text", [(0.2, "< 1 s"), (42, "42 s"), (185, "3 min 5 s"), (7800, "2 h 10 min"),
                                    (float("inf"), "?")])
def test_format_seconds(s, text):
    assert format_seconds(s) == text
