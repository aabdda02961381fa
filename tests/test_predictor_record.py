"""A policy records the predictor model file it was trained beside, and a run beside another file
says so: the digests by hand, the training writers' records, the benchmark's and eval-rl's notes."""

from __future__ import annotations

import hashlib
import json

import pytest
import torch

from baselines.ppo_power import PowerSpec, train
from baselines.predictor_record import PREDICTOR_DIGEST_KEY, mismatch_note, predictor_digest, predictor_file
from baselines.rl_power import load_power_policy, save_power_policy
from covert_env.config import make_config
from covert_uav import cli
from covert_uav.benchmark import Resources, pairing
from predictors.learned.base import MODELS_DIR

torch.set_num_threads(1)

TINY = dict(preset="hard_flocking", num_envs=2, rollout_steps=8, episode_steps=16, minibatches=2, hidden=8,
            eval_envs=1, eval_steps=4, eval_every=1, checkpoint_every=1, env_steps=32)


def _sha(path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@pytest.fixture(scope="module")
def gkae_policy(tmp_path_factory):
    out = tmp_path_factory.mktemp("record") / "rl_power.pt"
    train(PowerSpec(**TINY, predictor="gkae"), out, note=lambda m: None)
    return out


def _resigned(src, dst, **meta_edits):
    """A copy of policy file ``src`` written by the package's writer with its metadata edited."""
    net, meta = load_power_policy(src, "central")
    save_power_policy(dst, net, {**meta, **meta_edits})
    return dst


def test_the_digest_is_the_file_a_scenario_loads():
    clean, noisy = make_config("paper"), make_config("hard_flocking_noisy")
    assert predictor_file("gkae", clean) == MODELS_DIR / "gkae.pt"
    assert predictor_file("gkae", noisy) == MODELS_DIR / "gkae_tracked.pt"  # a learned name runs tracked there
    assert predictor_digest("gkae", clean) == _sha(MODELS_DIR / "gkae.pt")
    assert predictor_digest("gkae", noisy) == _sha(MODELS_DIR / "gkae_tracked.pt")
    assert predictor_digest("gkae+tracker", clean) == _sha(MODELS_DIR / "gkae_tracked.pt")
    assert predictor_digest("gkae", clean, MODELS_DIR / "kae.pt") == _sha(MODELS_DIR / "kae.pt")
    for name in ("last_seen", "constant_turn", "constant_velocity", "oracle"):
        assert predictor_digest(name, clean) is None, name


def test_the_note_by_hand():
    clean = make_config("paper")
    now = _sha(MODELS_DIR / "gkae.pt")
    assert mismatch_note({"predictor": "gkae"}, "gkae", clean) is None  # a file written before the record
    assert mismatch_note({"predictor": "gkae", PREDICTOR_DIGEST_KEY: now}, "gkae", clean) is None
    assert mismatch_note({"predictor": "last_seen", PREDICTOR_DIGEST_KEY: None}, "last_seen", clean) is None
    text = mismatch_note({"predictor": "gkae", PREDICTOR_DIGEST_KEY: "ab" * 32}, "gkae", clean, where="P", hint="H")
    assert text.startswith("P was trained beside predictor 'gkae' with a model file of sha256 abababababab;")
    assert f"loads {str(MODELS_DIR / 'gkae.pt')!r} (sha256 {now[:12]})" in text and text.endswith(": H)")
    text = mismatch_note({"predictor": "last_seen", PREDICTOR_DIGEST_KEY: None}, "gkae", clean)
    assert "with no model file;" in text and now[:12] in text
    text = mismatch_note({"predictor": "gkae", PREDICTOR_DIGEST_KEY: now}, "gkae", make_config("hard_flocking_noisy"))
    assert "gkae_tracked.pt" in text  # trained on clean sensing, run where the tracked model is loaded


def test_training_records_the_file_its_env_loaded(gkae_policy, tmp_path):
    meta = json.loads(gkae_policy.with_suffix(".json").read_text())
    assert meta[PREDICTOR_DIGEST_KEY] == _sha(MODELS_DIR / "gkae.pt")  # hard_flocking senses perfectly
    _, loaded = load_power_policy(gkae_policy, "central")
    assert loaded[PREDICTOR_DIGEST_KEY] == meta[PREDICTOR_DIGEST_KEY]
    out = tmp_path / "cv.pt"
    train(PowerSpec(**TINY, predictor="constant_velocity"), out, note=lambda m: None)
    assert json.loads(out.with_suffix(".json").read_text())[PREDICTOR_DIGEST_KEY] is None


def test_the_gate_writer_records_it_and_takes_files_without_it(tmp_path):
    pytest.importorskip("stable_baselines3")
    from baselines.rl_policy import MODELS_DIR as POLICIES, META_KEYS, OPTIONAL_META_KEYS, load_policy
    from baselines.rl_training import policy_metadata
    from baselines.rl_spec import TrainSpec

    assert PREDICTOR_DIGEST_KEY in META_KEYS and PREDICTOR_DIGEST_KEY in OPTIONAL_META_KEYS
    meta = policy_metadata(TrainSpec(preset="hard_flocking_noisy", predictor="gkae"), "cmd")
    assert meta[PREDICTOR_DIGEST_KEY] == _sha(MODELS_DIR / "gkae_tracked.pt")
    _, shipped = load_policy(POLICIES / "ppo_paper.zip", "central")  # trained before the record: loads
    assert PREDICTOR_DIGEST_KEY not in shipped


def test_the_benchmark_notes_another_file_once(gkae_policy, tmp_path):
    config = make_config("hard_flocking")
    notes: list[str] = []
    same = Resources(note=notes.append, progress=False)
    assert same.plan(pairing("rl_power", None), config, "hard_flocking", {"rl_power": str(gkae_policy)}) is not None
    assert notes == []  # trained beside the shipped gkae.pt, run beside it
    other = _resigned(gkae_policy, tmp_path / "other.pt", **{PREDICTOR_DIGEST_KEY: "cd" * 32})
    moved = Resources(note=notes.append, progress=False)
    for _ in range(2):
        assert moved.plan(pairing("rl_power", None), config, "hard_flocking", {"rl_power": str(other)}) is not None
    (note,) = notes
    assert note.startswith(f"note: rl_power policy {str(other)!r} was trained beside predictor 'gkae' with a model "
                           "file of sha256 cdcdcdcdcdcd;") and note.endswith("--model gkae=FILE)")
    notes.clear()
    own = Resources(note=notes.append, progress=False, model_paths={"gkae": str(MODELS_DIR / "gkae.pt")})
    assert own.plan(pairing("rl_power", None), config, "hard_flocking", {"rl_power": str(gkae_policy)}) is not None
    assert notes == []  # a file of one's own that is the training file


def test_eval_rl_notes_another_file(gkae_policy, tmp_path, capsys):
    other = _resigned(gkae_policy, tmp_path / "other.pt", **{PREDICTOR_DIGEST_KEY: "ef" * 32})
    args = ["eval-rl", "--preset", "hard_flocking", "--seeds", "1", "--steps", "3", "--no-references"]
    assert cli.main([*args, "--policy", str(gkae_policy)]) == 0
    assert "note:" not in capsys.readouterr().err
    assert cli.main([*args, "--policy", str(other)]) == 0
    err = capsys.readouterr().err
    assert "sha256 efefefefefef" in err and err.strip().endswith("--predictor gkae:FILE)")
