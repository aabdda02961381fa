"""Sign policy files written before the file digest (``covert_rl.sha256``) existed.

    python -m tools.sign_policies baselines/models/ppo_*.zip

Each file is checked first as the old loader did (a PPO zip with this project's
metadata whose weights match the ``weights_sha256`` stored with them); then the
digest member is appended and every other member is kept byte for byte (weights,
optimizer state, SB3 data, metadata unchanged). A file that is already signed
is verified and left alone. Written atomically.
"""

from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path


def sign(path: Path) -> str:
    from stable_baselines3 import PPO

    from baselines.rl_policy import (DIGEST_MEMBER, META_ATTR, _members, atomic_write, file_digest,
                                     signed_zip, weights_digest)

    where = f"RL policy file {str(path)!r}"
    raw = path.read_bytes()
    members = _members(raw, where)
    if DIGEST_MEMBER in members:
        if members[DIGEST_MEMBER].decode("ascii", "replace") != file_digest(members):
            raise ValueError(f"{where} is signed but does not match its digest; not re-signing it")
        return "already signed"
    meta = json.loads(members["data"])[META_ATTR]
    model = PPO.load(io.BytesIO(raw), device="cpu")
    if weights_digest(model) != meta["weights_sha256"]:
        raise ValueError(f"{where}: its weights do not match their stored digest; not signing it")
    signed = signed_zip(members)
    check = _members(signed, where)
    assert all(check[k] == v for k, v in members.items()) and check[DIGEST_MEMBER].decode() == file_digest(members)
    atomic_write(path, lambda f: f.write(signed))
    return "signed (members unchanged)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("files", nargs="+", type=Path)
    args = parser.parse_args(argv)
    for path in args.files:
        print(f"{path}: {sign(path)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
