"""The progress lines of slow steps (pcmp_torch/_progress.py): on standard error, and silenced on request."""

from pcmp_torch._progress import say


def test_say_writes_one_prefixed_line_to_stderr_unless_quiet(capsys, monkeypatch):
    monkeypatch.delenv("PCMP_TORCH_QUIET", raising=False)
    say("building the step")
    out = capsys.readouterr()
    assert out.err == "[pcmp_torch] building the step\n" and out.out == ""
    monkeypatch.setenv("PCMP_TORCH_QUIET", "1")
    say("building the step")
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("PCMP_TORCH_QUIET", "0")  # only "1" silences
    say("x")
    assert capsys.readouterr().err == "[pcmp_torch] x\n"
