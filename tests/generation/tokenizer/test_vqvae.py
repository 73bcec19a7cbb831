"""The VQ-VAE motion tokenizer: shapes, loss terms, EMA codebook, dead-code reset, persistence."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from generation.data.procedural import generate
from generation.data.scene import sample_scene
from generation.smpl.motion import SMPLMotion
from generation.tokenizer.config import PRESETS, LossWeights, TokenizerConfig
from generation.tokenizer.features import fit_normalizer, motion_to_features
from generation.tokenizer.losses import vq_loss
from generation.tokenizer.model import MotionVQVAE
from generation.tokenizer.quantizer import EMAQuantizer

TINY = TokenizerConfig.preset("tiny")


@pytest.fixture(scope="module")
def wave() -> SMPLMotion:
    rng = np.random.default_rng(0)
    return generate(sample_scene("wave", rng), rng)


def random_motion(t: int, seed: int = 0) -> SMPLMotion:
    rng = np.random.default_rng(seed)
    return SMPLMotion(fps=30.0, pose=0.3 * rng.standard_normal((t, 66)), trans=rng.standard_normal((t, 3)))


def tiny_model(seed: int = 0, motions: list[SMPLMotion] | None = None) -> MotionVQVAE:
    torch.manual_seed(seed)
    normalizer = fit_normalizer(motions) if motions else None
    return MotionVQVAE(TINY, normalizer)


def test_presets_follow_the_paper_table():
    paper = PRESETS["paper"]
    assert (paper.down, paper.stride, paper.code_dim, paper.codebook_size, paper.width, paper.depth) == (
        2,
        2,
        512,
        2048,
        512,
        3,
    )
    assert paper.loss == LossWeights(1.0, 0.02, 0.10, 0.5, 0.8)
    assert PRESETS["cpu"].codebook_size == 2048 and PRESETS["cpu"].frames_per_token == 4
    with pytest.raises(ValueError, match="codebook_size"):
        dataclasses.replace(TINY, codebook_size=0)
    with pytest.raises(ValueError, match="preset"):
        TokenizerConfig.preset("huge")


def test_encode_decode_shapes():
    model = tiny_model().eval()
    ids = model.encode(random_motion(37))
    assert ids.shape == (math.ceil(37 / 4),) == (10,)
    assert ids.dtype == np.int64 and ids.min() >= 0 and ids.max() < TINY.codebook_size
    out = model.decode(ids, fps=30.0)
    assert out.num_frames == 40 and out.fps == 30.0
    assert model.round_trip(random_motion(37)).num_frames == 37
    batch = model.encode_tensor(torch.zeros(3, 16, 69))
    assert batch.shape == (3, 4)
    assert model.decode_tensor(batch).shape == (3, 16, 69)
    with pytest.raises(ValueError, match="multiple of 4"):
        model.encode_tensor(torch.zeros(1, 10, 69))
    with pytest.raises(ValueError, match="fps"):
        model.encode(SMPLMotion(fps=60.0, pose=np.zeros((8, 66)), trans=np.zeros((8, 3))))


def test_edge_padding_repeats_the_last_frame():
    model = tiny_model().eval()
    motion = random_motion(37)
    padded = SMPLMotion(
        fps=30.0,
        pose=np.pad(motion.pose, ((0, 3), (0, 0)), mode="edge"),
        trans=np.pad(motion.trans, ((0, 3), (0, 0)), mode="edge"),
    )
    np.testing.assert_array_equal(model.encode(motion), model.encode(padded))


def test_encode_is_deterministic_in_eval_mode():
    model = tiny_model(motions=[random_motion(64)])
    x = torch.as_tensor(motion_to_features(random_motion(64)))[None]
    model.train()
    model(model.normalize(x))  # one training step initializes the codebook from data
    model.eval()
    codebook = model.quantizer.codebook.clone()
    first = model.encode(random_motion(64, seed=3))
    np.testing.assert_array_equal(first, model.encode(random_motion(64, seed=3)))
    assert torch.equal(codebook, model.quantizer.codebook)  # eval and encode never touch the codebook


def test_loss_terms_match_hand_computed_values():
    g = torch.Generator().manual_seed(1)
    m, m_hat = torch.randn(2, 8, 69, generator=g), torch.randn(2, 8, 69, generator=g)
    z_e, z_q = torch.randn(2, 5, 2, generator=g), torch.randn(2, 5, 2, generator=g)
    w = LossWeights()
    terms = vq_loss(m, m_hat, z_e, z_q, w)
    a, b = m.numpy().astype(np.float64), m_hat.numpy().astype(np.float64)
    expected = {
        "recon": np.abs(a - b).mean(),
        "commit": ((z_e.numpy() - z_q.numpy()) ** 2).mean(),
        "vel": np.abs(np.diff(a, axis=1) - np.diff(b, axis=1)).mean(),
        "root_rot": np.abs(a[..., 0:3] - b[..., 0:3]).mean(),
        # Positions: running sums of the horizontal steps (66:68) and the height (68).
        "root_pos": np.concatenate([np.abs(np.cumsum(a[..., 66:68] - b[..., 66:68], axis=1)),
                                    np.abs(a[..., 68:69] - b[..., 68:69])], axis=-1).mean(),
    }
    expected["total"] = (
        1.0 * expected["recon"]
        + 0.02 * expected["commit"]
        + 0.10 * expected["vel"]
        + 0.5 * expected["root_rot"]
        + 0.8 * expected["root_pos"]
    )
    assert set(terms) == set(expected)
    for name, value in expected.items():
        assert float(terms[name]) == pytest.approx(value, rel=1e-5), name


def test_commitment_trains_the_encoder_not_the_codebook():
    z_e = torch.randn(1, 4, 3, requires_grad=True)
    z_q = torch.randn(1, 4, 3, requires_grad=True)
    m = torch.zeros(1, 4, 69)
    vq_loss(m, m, z_e, z_q, LossWeights())["commit"].backward()
    assert z_e.grad is not None and z_e.grad.abs().sum() > 0
    assert z_q.grad is None


def test_dead_code_reset_revives_unused_codes():
    torch.manual_seed(0)
    q = EMAQuantizer(codebook_size=16, code_dim=4, decay=0.99, reset_threshold=1.0).train()
    z_e = torch.randn(2, 4, 6)
    q(z_e)  # initializes from data
    q.ema_count.fill_(50.0)
    q.ema_sum.copy_(q.codebook * 50.0)  # consistent EMA state: codes stay where they are
    dead = torch.tensor([2, 5, 11])
    q.ema_count[dead] = 0.0
    before = q.codebook.clone()
    batch = torch.randn(2, 4, 6) + 10.0  # far from every current code
    q(batch)
    rows = batch.permute(0, 2, 1).reshape(-1, 4)
    for k in dead.tolist():
        assert not torch.allclose(q.codebook[k], before[k])
        assert torch.isclose(q.codebook[k][None], rows, atol=1e-6).all(dim=1).any(), k  # one of the batch's vectors
        assert q.ema_count[k] == 1.0
    alive = torch.ones(16, dtype=torch.bool)
    alive[dead] = False
    assert (q.codebook[alive] - before[alive]).abs().max() < 1.0  # the others only drifted by EMA


def test_dead_after_steps_keeps_rarely_used_codes_and_redraws_only_the_unused():
    # The EMA threshold re-draws a code whose usage per batch is below 1 even while it is in use (with
    # 1,024 latents over 2,048 codes that was about 1,200 live codes a step); the step rule keeps it.
    torch.manual_seed(0)
    steps = 5
    rules = {"ema": EMAQuantizer(16, 4, decay=0.99, reset_threshold=1.0).train(),
             "steps": EMAQuantizer(16, 4, decay=0.99, dead_after_steps=steps).train()}
    for q in rules.values():
        q(torch.randn(2, 4, 6))  # initialize from data
        q.codebook.copy_(torch.arange(16.0)[:, None].repeat(1, 4) * 10.0)  # codes far apart on a line
        q.ema_sum.copy_(q.codebook)
        q.ema_count.fill_(1.0)
    code_of = {k: torch.full((1, 4, 1), 10.0 * k) for k in range(16)}
    for q in rules.values():
        resets = []
        for step in range(3 * steps):
            # Codes 0-7 are used every step, code 8 every other step (alive, rarely), codes 9-15 never.
            used = [*range(8), *([8] if step % 2 == 0 else [])]
            before = q.codebook.clone()
            q(torch.cat([code_of[k] for k in used], dim=2))
            resets.append({k for k in range(16) if not torch.equal(q.codebook[k], before[k])
                           and (q.codebook[k] - before[k]).abs().max() > 1.0})
        q.redrawn = set().union(*resets)
    assert 8 in rules["ema"].redrawn  # the old rule throws away a code in use
    assert 8 not in rules["steps"].redrawn and not set(range(8)) & rules["steps"].redrawn
    assert set(range(9, 16)) <= rules["steps"].redrawn  # the unused ones come back as data
    assert int(rules["steps"].unused_steps[8]) <= 1


def test_the_step_rule_is_saved_and_old_tokenizers_load_without_its_counter():
    fresh = MotionVQVAE(dataclasses.replace(TINY, dead_after_steps=7))
    assert "quantizer.unused_steps" in fresh.state_dict()
    assert "quantizer.unused_steps" not in MotionVQVAE(TINY).state_dict()  # EMA-rule files keep their tensors
    with pytest.raises(ValueError, match="dead_after_steps"):
        dataclasses.replace(TINY, dead_after_steps=-1)
    saved = TINY.to_dict()
    del saved["dead_after_steps"]  # a config.json written before the field
    assert TokenizerConfig.from_dict(saved).dead_after_steps == 0


def test_ema_update_moves_a_used_code_toward_its_assigned_mean():
    torch.manual_seed(0)
    q = EMAQuantizer(codebook_size=8, code_dim=3, decay=0.99, reset_threshold=1.0).train()
    q(torch.randn(1, 3, 8))
    q.ema_count.fill_(10.0)
    q.ema_sum.copy_(q.codebook * 10.0)
    k = 0
    target = q.codebook[k] + torch.tensor([0.05, -0.03, 0.02])
    z_e = target[None, :, None].repeat(1, 1, 4)  # four vectors, all nearest to code k
    assert (q.nearest(z_e.permute(0, 2, 1).reshape(-1, 3)) == k).all()
    before = q.codebook[k].clone()
    q(z_e)
    expected = (0.99 * 10.0 * before + 0.01 * 4 * target) / (0.99 * 10.0 + 0.01 * 4)
    torch.testing.assert_close(q.codebook[k], expected, atol=1e-5, rtol=1e-4)
    assert (q.codebook[k] - target).norm() < (before - target).norm()


# 400 steps passed on one CPU (Intel) and reached only 0.35x on another (AMD): kernel rounding takes the
# runs apart); 800 reach 0.20x on the second, well inside the bound.
OVERFIT_STEPS = 800


def test_overfits_one_procedural_motion(wave):
    model = tiny_model(motions=[wave]).train()
    t = (wave.num_frames // 4) * 4
    x = model.normalize(torch.as_tensor(motion_to_features(wave)[:t]))[None]
    opt = torch.optim.Adam(model.parameters(), lr=4e-3)
    with torch.no_grad():
        initial = float((model(x)["recon"] - x).abs().mean())
    for _ in range(OVERFIT_STEPS):
        terms, _ = model.compute_loss(x)
        opt.zero_grad()
        terms["total"].backward()
        opt.step()
    model.eval()
    rec = model.normalize(torch.as_tensor(motion_to_features(model.round_trip(wave))))
    ref = model.normalize(torch.as_tensor(motion_to_features(wave)))
    final = float((rec - ref).abs().mean())
    mean_baseline = float(ref.abs().mean())  # the error of always predicting the mean pose
    print(f"normalized L1: initial {initial:.4f}, mean-pose {mean_baseline:.4f}, after {OVERFIT_STEPS} steps {final:.4f}")
    assert final < 0.3 * initial and final < 0.4 * mean_baseline, (initial, mean_baseline, final)


def test_save_load_gives_identical_outputs(tmp_path):
    model = tiny_model(motions=[random_motion(64)])
    model.train()
    model(model.normalize(torch.as_tensor(motion_to_features(random_motion(64)))[None]))
    model.eval()
    model.save_pretrained(tmp_path / "tok")
    model.save_pretrained(tmp_path / "tok")  # overwriting an existing folder works
    assert sorted(p.name for p in (tmp_path / "tok").iterdir()) == ["config.json", "model.safetensors"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    loaded = MotionVQVAE.from_pretrained(tmp_path / "tok")
    assert loaded.config == model.config
    motion = random_motion(37, seed=5)
    ids = model.encode(motion)
    np.testing.assert_array_equal(ids, loaded.encode(motion))
    np.testing.assert_array_equal(model.decode(ids).pose, loaded.decode(ids).pose)
    np.testing.assert_array_equal(model.normalizer.std, loaded.normalizer.std)
    assert TokenizerConfig.from_dict(json.loads(json.dumps(model.config.to_dict()))) == model.config


def test_bad_folders_are_one_line_value_errors(tmp_path):
    model = tiny_model()
    with pytest.raises(ValueError, match="no config.json"):
        MotionVQVAE.from_pretrained(tmp_path / "missing")
    model.save_pretrained(tmp_path / "tok")
    config = tmp_path / "tok" / "config.json"
    good = config.read_text()
    config.write_text("{not json")
    with pytest.raises(ValueError, match="invalid JSON"):
        MotionVQVAE.from_pretrained(tmp_path / "tok")
    doc = json.loads(good)
    doc["config"]["width"] = -3
    config.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="width"):
        MotionVQVAE.from_pretrained(tmp_path / "tok")
    doc = json.loads(good)
    doc["config"]["width"] = 48  # valid config, but the weights were saved for width 32
    config.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match="has shape") as info:
        MotionVQVAE.from_pretrained(tmp_path / "tok")
    assert "\n" not in str(info.value)
    config.write_text(good)
    (tmp_path / "tok" / "model.safetensors").write_bytes(b"\x00garbage")
    with pytest.raises(ValueError, match="unreadable"):
        MotionVQVAE.from_pretrained(tmp_path / "tok")
