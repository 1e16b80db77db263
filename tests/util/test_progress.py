"""The dependency-free progress bar: off unless stderr is a terminal, quiet wins, counts."""

from __future__ import annotations

import io

import pytest

from crane_env.util.progress import Progress, progress


class Terminal(io.StringIO):
    """A text stream that says it is a terminal."""

    def isatty(self) -> bool:
        return True


def test_disabled_on_a_stream_that_is_not_a_terminal():
    out = io.StringIO()
    with progress(total=3, desc="work", stream=out) as bar:
        for _ in range(3):
            bar.update()
    assert not bar.enabled and bar.n == 3 and bar.closed
    assert out.getvalue() == ""


def test_enabled_on_a_terminal_and_when_forced():
    for stream, enabled in ((Terminal(), None), (io.StringIO(), True)):
        with progress(total=4, desc="episodes", stream=stream, enabled=enabled,
                      interval=0.0) as bar:  # fmt: skip
            bar.update(3)
            bar.set_postfix("LQR")
        text = stream.getvalue()
        assert bar.enabled
        assert text.startswith("\r") and text.endswith("\n") and text.count("\n") == 1
        last = text.rstrip("\n").split("\r")[-1]
        assert last.startswith("episodes:  75% [")
        assert "3/4" in last and last.rstrip().endswith("LQR")
        assert "#" * 18 + "-" * 6 in last  # 3/4 of the 24-character bar


def test_quiet_wins_over_a_terminal_and_over_forcing():
    for kw in ({"stream": Terminal()}, {"stream": Terminal(), "enabled": True}):
        bar = progress(total=2, quiet=True, **kw)
        bar.update(2)
        bar.close()
        assert not bar.enabled and kw["stream"].getvalue() == ""


def test_wraps_an_iterable_and_counts_without_a_total():
    out = io.StringIO()
    items = list(progress(range(5), "items", stream=out, enabled=True, interval=0.0))
    assert items == [0, 1, 2, 3, 4]
    assert "5/5" in out.getvalue().split("\r")[-1]
    gen = progress((i for i in range(3)), "gen", stream=out, enabled=True)
    assert gen.total is None and list(gen) == [0, 1, 2] and gen.n == 3
    assert out.getvalue().split("\r")[-1].startswith("gen: 3 ")
    with pytest.raises(TypeError):
        iter(Progress(total=1)).__next__()


def test_callback_style_set_and_redraw_interval():
    out = io.StringIO()
    bar = progress(10, "fit", stream=out, enabled=True, interval=3600.0)
    for k in range(1, 11):
        bar.set(k, total=10)  # callback(done, total)
    assert out.getvalue().count("\r") == 1  # only the first draw within the interval
    bar.close()
    bar.close()  # closing twice draws once
    text = out.getvalue()
    assert text.count("\r") == 2 and text.endswith("\n")
    assert "100% [" + "#" * 24 + "] 10/10 0:00<0:00" in text.split("\r")[-1]


def test_write_keeps_messages_on_their_own_lines():
    out = io.StringIO()
    with progress(total=2, stream=out, enabled=True, interval=0.0) as bar:
        bar.update()
        bar.write("halfway")
        bar.update()
    lines = out.getvalue().split("\n")
    assert lines[0].endswith("halfway") and lines[0].split("\r")[-1] == "halfway"
    plain = io.StringIO()
    bar = progress(total=1, stream=plain)  # disabled: the message alone
    bar.write("note")
    assert plain.getvalue() == "note\n"
