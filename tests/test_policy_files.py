"""Policy files: the digest covers every member and every metadata field, so each corrupted
or edited variant of a shipped policy is refused with a ValueError naming the file; an intact
copy and a file written by the package's writer load."""

from __future__ import annotations

import io
import json
import warnings
import zipfile
from pathlib import Path

import pytest
import torch

from baselines.predictor_record import PREDICTOR_DIGEST_KEY
from baselines.rl_policy import (DIGEST_MEMBER, MODELS_DIR, META_KEYS, SB3_MEMBERS, file_digest, load_policy,
                                 save_policy, signed_zip)

torch.set_num_threads(1)

SOURCE = MODELS_DIR / "ppo_paper.zip"


def _members(raw: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(raw)) as z:
        return {n: z.read(n) for n in z.namelist()}


def _zip(members: dict[str, bytes] | list[tuple[str, bytes]]) -> bytes:
    """A well-formed zip (valid CRCs) of exactly these members: corruption the zip layer cannot see."""
    out = io.BytesIO()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # "Duplicate name": the point of one variant
        with zipfile.ZipFile(out, "w") as z:
            for name, blob in (members.items() if isinstance(members, dict) else members):
                z.writestr(name, blob)
    return out.getvalue()


def _flip(blob: bytes, at: int) -> bytes:
    b = bytearray(blob)
    b[at % len(b)] ^= 0x01
    return bytes(b)


def _edit_data(members: dict[str, bytes], edit) -> dict[str, bytes]:
    data = json.loads(members["data"])
    edit(data)
    return {**members, "data": json.dumps(data, indent=4).encode()}


def _variants() -> dict[str, bytes]:
    raw = SOURCE.read_bytes()
    m = _members(raw)
    meta = lambda f: (lambda d: f(d["covert_rl"]))  # noqa: E731
    out: dict[str, bytes] = {}
    for name in list(SB3_MEMBERS) + [DIGEST_MEMBER]:  # one flipped bit, the zip's CRCs recomputed
        for where, at in (("first", 0), ("middle", len(m[name]) // 2), ("last", -1)):
            out[f"flip {where} byte of {name}"] = _zip({**m, name: _flip(m[name], at)})
    for name in list(SB3_MEMBERS) + [DIGEST_MEMBER]:
        out[f"without {name}"] = _zip({k: v for k, v in m.items() if k != name})
    for at in (40, len(raw) // 3, len(raw) // 2, len(raw) - 30):  # raw bytes: CRC or header broken
        out[f"raw byte {at} flipped"] = _flip(raw, at)
    out["truncated to half"] = raw[: len(raw) // 2]
    out["empty file"] = b""
    out["extra member evil.pth"] = _zip({**m, "evil.pth": m["policy.pth"]})
    out["extra member notes.txt"] = _zip({**m, "notes.txt": b"hello"})
    out["member data twice"] = _zip(list(m.items()) + [("data", m["data"])])
    out["digest member empty"] = _zip({**m, DIGEST_MEMBER: b""})
    out["digest of another file"] = _zip({**m, DIGEST_MEMBER: file_digest({"x": b"y"}).encode()})
    edits = {
        "metadata preset edited": meta(lambda d: d.update(preset="hard")),
        "metadata predictor edited": meta(lambda d: d.update(predictor="oracle")),
        "metadata seed edited": meta(lambda d: d.update(seed=1)),
        "metadata command edited": meta(lambda d: d.update(command="rm -rf")),
        "metadata scenario field edited": meta(lambda d: d["scenario"].update(target_snr_db=15.0)),
        "metadata spec field edited": meta(lambda d: d["spec"].update(n_epochs=9)),
        "metadata weights digest edited": meta(lambda d: d.update(weights_sha256="0" * 64)),
        "metadata extra key": meta(lambda d: d.update(note="x")),
        "metadata key removed": meta(lambda d: d.pop("command")),
        "data gamma='abc'": lambda d: d.update(gamma="abc"),
        "data n_epochs edited": lambda d: d.update(n_epochs=5),
        "data extra key": lambda d: d.update(extra=1),
    }
    for label, edit in edits.items():
        out[label] = _zip(_edit_data(m, edit))
    # re-signed with the package's digest (not its writer): the key check and the weights digest hold
    out["re-signed with an extra metadata key"] = signed_zip(_edit_data(m, meta(lambda d: d.update(note="x"))))
    out["re-signed without a metadata key"] = signed_zip(_edit_data(m, meta(lambda d: d.pop("preset"))))
    state = torch.load(io.BytesIO(m["policy.pth"]), weights_only=True)
    state = {k: v * 1.01 if v.is_floating_point() else v for k, v in state.items()}
    buf = io.BytesIO()
    torch.save(state, buf)
    out["re-signed with scaled weights, old weights digest"] = signed_zip({**m, "policy.pth": buf.getvalue()})
    return out


VARIANTS = _variants()


def test_there_are_many_variants_and_the_intact_copy_loads(tmp_path):
    assert len(VARIANTS) >= 48
    copy = tmp_path / "intact.zip"
    copy.write_bytes(SOURCE.read_bytes())
    model, meta = load_policy(copy, "central")
    assert set(meta) == META_KEYS - {PREDICTOR_DIGEST_KEY} and meta["preset"] == "paper"  # written before that record
    assert _members(SOURCE.read_bytes())[DIGEST_MEMBER].decode() == file_digest(_members(SOURCE.read_bytes()))


@pytest.mark.parametrize("label", sorted(VARIANTS))
def test_each_corrupted_variant_is_refused_naming_the_file(tmp_path, label):
    path = tmp_path / "corrupted_policy.zip"
    path.write_bytes(VARIANTS[label])
    with pytest.raises(ValueError, match=r"RL policy file '.*corrupted_policy\.zip'"):
        load_policy(path, "central")


def test_the_writer_signs_every_member_and_refuses_unknown_metadata(tmp_path):
    model, meta = load_policy(SOURCE, "central")
    fields = {k: v for k, v in meta.items() if k != "weights_sha256"}
    out = save_policy(model, tmp_path / "resaved.zip", {**fields, "seed": 7})
    again, meta2 = load_policy(out, "central")
    assert meta2["seed"] == 7 and meta2["weights_sha256"] == meta["weights_sha256"]
    assert json.loads(out.with_suffix(".json").read_text()) == meta2
    names = zipfile.ZipFile(out).namelist()
    assert names[-1] == DIGEST_MEMBER and set(names) <= set(SB3_MEMBERS) | {DIGEST_MEMBER}
    with pytest.raises(ValueError, match=r"bad\.zip.*unknown key\(s\) \['note'\]"):
        save_policy(model, tmp_path / "bad.zip", {**fields, "note": "x"})
    assert not (tmp_path / "bad.zip").exists()
    model.save(tmp_path / "plain_sb3.zip", include=["covert_rl"])  # SB3's own writer: no digest
    with pytest.raises(ValueError, match=r"plain_sb3\.zip.*no file digest"):
        load_policy(tmp_path / "plain_sb3.zip", "central")
