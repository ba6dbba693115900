"""Checkpoint files: round trip, and every refusal branch reached with a well-formed file (so the check
that refuses it is the one under test, not torch.load failing first)."""

import hashlib
import io

import pytest
import torch

from pcmp_torch import checkpoint


def _payload(obj) -> bytes:
    buf = io.BytesIO()
    torch.save(obj, buf)
    return buf.getvalue()


def _write_outer(path, **outer):
    torch.save(outer, path)
    return path


def test_round_trip(tmp_path):
    obj = {"w": torch.arange(6.0).reshape(2, 3), "n": 3, "name": "x"}
    path = checkpoint.save(obj, tmp_path / "a.ckpt")
    assert path == tmp_path / "a.ckpt" and not (tmp_path / "a.ckpt.tmp").exists()
    back = checkpoint.load(path)
    assert back.keys() == obj.keys() and torch.equal(back["w"], obj["w"]) and back["n"] == 3 and back["name"] == "x"
    outer = torch.load(path, weights_only=True)
    assert outer["format"] == checkpoint.FORMAT
    assert outer["sha256"] == hashlib.sha256(outer["payload"]).hexdigest()


def test_stale_checksum_refused(tmp_path):
    """A well-formed checkpoint whose payload was replaced (a readable torch.save of other data) but
    whose checksum was not: refused with the checksum's message."""
    good = _payload({"w": torch.ones(3)})
    other = _payload({"w": torch.zeros(3)})
    path = _write_outer(tmp_path / "stale.ckpt", format=checkpoint.FORMAT, sha256=hashlib.sha256(good).hexdigest(),
                        payload=other)
    with pytest.raises(ValueError, match="checksum mismatch"):
        checkpoint.load(path)
    # the same file with the right checksum loads (the refusal was the checksum's alone)
    ok = _write_outer(tmp_path / "ok.ckpt", format=checkpoint.FORMAT, sha256=hashlib.sha256(other).hexdigest(), payload=other)
    assert torch.equal(checkpoint.load(ok)["w"], torch.zeros(3))


def test_missing_payload_or_checksum_refused(tmp_path):
    p = _payload({"a": 1})
    no_payload = _write_outer(tmp_path / "a.ckpt", format=checkpoint.FORMAT, sha256=hashlib.sha256(p).hexdigest())
    no_sum = _write_outer(tmp_path / "b.ckpt", format=checkpoint.FORMAT, payload=p)
    for path in (no_payload, no_sum):
        with pytest.raises(ValueError, match="checksum mismatch"):
            checkpoint.load(path)


def test_wrong_format_refused(tmp_path):
    p = _payload({"a": 1})
    other = _write_outer(tmp_path / "f.ckpt", format="another-format-1", sha256=hashlib.sha256(p).hexdigest(), payload=p)
    with pytest.raises(ValueError, match="is not a pcmp_torch-checkpoint-1 file"):
        checkpoint.load(other)
    torch.save([1, 2, 3], tmp_path / "list.ckpt")  # readable, but not a dict
    with pytest.raises(ValueError, match="is not a pcmp_torch-checkpoint-1 file"):
        checkpoint.load(tmp_path / "list.ckpt")


def test_unreadable_and_missing_files(tmp_path):
    (tmp_path / "junk.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="is not a readable checkpoint"):
        checkpoint.load(tmp_path / "junk.ckpt")
    with pytest.raises(FileNotFoundError):
        checkpoint.load(tmp_path / "absent.ckpt")


def test_save_replaces_atomically(tmp_path):
    path = checkpoint.save({"v": 1}, tmp_path / "c.ckpt")
    checkpoint.save({"v": 2}, str(path))
    assert checkpoint.load(path) == {"v": 2}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["c.ckpt"]


class _Opaque:
    """An arbitrary picklable object: loading it would execute pickle's object construction."""


def test_arbitrary_objects_are_never_unpickled(tmp_path):
    """Both loads are weights-only: an arbitrary object in the payload or in the outer dict is refused."""
    path = checkpoint.save({"x": _Opaque()}, tmp_path / "inner.ckpt")
    with pytest.raises(Exception, match="[Ww]eights only load failed|Unsupported global"):
        checkpoint.load(path)
    p = _payload({"a": 1})
    outer = _write_outer(tmp_path / "outer.ckpt", format=checkpoint.FORMAT, sha256=hashlib.sha256(p).hexdigest(), payload=p,
                         extra=_Opaque())
    with pytest.raises(ValueError, match="is not a readable checkpoint"):
        checkpoint.load(outer)
