"""HapticSegmenter: shapes per variant, parameter groups, a tiny overfit. (Constant input dims:
the policy's scale floor, `test_policy.py`.)"""

from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from lerobot_dexskills.policies.dexskills.segmenter import MLP, Dropout, HapticSegmenter, ResidualBlock, SegmenterOutput

SMALL = {"encoder_dims": (32, 16), "latent_dim": 16, "label_decoder_dims": (12, 8)}


@pytest.mark.parametrize(
    ("input_dim", "target_dim", "use_decoder"),
    [
        (330, 330, True),  # DexSkills (next window) and the feature-recovery AE (same window): same dims
        (330, 0, False),  # feature encoder + LD
        (81, 81, True),  # raw haptic data (state only)
        (249, 249, True),  # calculated features only
        (294, 294, True),  # features without the 12 log-cov dims
    ],
)
def test_shapes_for_each_variant(input_dim, target_dim, use_decoder):
    model = HapticSegmenter(input_dim, target_dim, 20, use_decoder=use_decoder)
    out = model(torch.randn(5, input_dim))
    assert isinstance(out, SegmenterOutput)
    assert out.latent.shape == (5, 512)
    assert out.logits.shape == (5, 20)
    assert out.label_features.shape == (5, 128)
    if use_decoder:
        assert out.reconstruction.shape == (5, target_dim)
    else:
        assert out.reconstruction is None and model.decoder is None


def test_default_architecture_matches_the_authors():
    model = HapticSegmenter(330, 330, 20)
    enc = [m.out_features for m in model.encoder if isinstance(m, torch.nn.Linear)]
    dec = [m.out_features for m in model.decoder if isinstance(m, torch.nn.Linear)]
    lab = [m.out_features for m in model.label_trunk if isinstance(m, torch.nn.Linear)] + [model.label_head.out_features]
    assert enc == [1024, 512, 512, 512, 512, 512]
    assert dec == [512, 512, 512, 512, 1024, 330]
    assert lab == [256, 128, 20]
    assert len(model.residual) == 2 and all(isinstance(b, ResidualBlock) for b in model.residual)


@pytest.mark.parametrize("use_decoder", [True, False])
def test_parameter_groups_are_disjoint_and_cover_the_model(use_decoder):
    model = HapticSegmenter(20, 20, 4, use_decoder=use_decoder, norm="layer", **SMALL)
    ae = {id(p) for p in model.autoencoder_parameters()}
    ld = {id(p) for p in model.label_decoder_parameters()}
    every = {id(p) for p in model.parameters()}
    assert ae and ld
    assert not ae & ld
    assert ae | ld == every
    residual = {id(p) for p in model.residual.parameters()}
    assert residual and residual <= ae  # the residual blocks are trained with the AE


def test_invalid_arguments_are_rejected():
    with pytest.raises(ValueError, match="activation"):
        HapticSegmenter(10, 10, 3, activation="nope", **SMALL)
    with pytest.raises(ValueError, match="norm"):
        HapticSegmenter(10, 10, 3, norm="group", **SMALL)
    with pytest.raises(ValueError, match="target_dim"):
        HapticSegmenter(10, 0, 3, use_decoder=True, **SMALL)
    with pytest.raises(ValueError, match=r"\[B, 10\]"):
        HapticSegmenter(10, 10, 3, **SMALL)(torch.randn(2, 11))
    with pytest.raises(ValueError, match="dropout"):
        MLP(4, [4], dropout=1.0)


@pytest.mark.parametrize("norm", [None, "layer", "batch"])
def test_tiny_overfit_loss_decreases(norm):
    torch.manual_seed(0)
    x = torch.randn(32, 12)
    y_next = torch.roll(x, 1, dims=1)
    labels = torch.randint(0, 3, (32,))
    model = HapticSegmenter(12, 12, 3, norm=norm, **SMALL)
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)

    def loss_fn() -> torch.Tensor:
        out = model(x)
        return F.mse_loss(out.reconstruction, y_next) + F.cross_entropy(out.logits, labels)

    model.train()
    first = loss_fn().item()
    for _ in range(150):
        opt.zero_grad()
        loss = loss_fn()
        loss.backward()
        opt.step()
    model.eval()
    with torch.no_grad():
        last = loss_fn().item()
        acc = (model(x).logits.argmax(1) == labels).float().mean().item()
    assert last < 0.5 * first
    assert acc == 1.0


def test_two_stage_training_touches_only_its_group():
    torch.manual_seed(0)
    model = HapticSegmenter(8, 8, 3, **SMALL)
    x, labels = torch.randn(16, 8), torch.randint(0, 3, (16,))
    ld_before = [p.detach().clone() for p in model.label_decoder_parameters()]
    opt = torch.optim.SGD(model.autoencoder_parameters(), lr=0.1)
    F.mse_loss(model(x).reconstruction, x).backward()
    opt.step()
    assert all(torch.equal(a, b) for a, b in zip(ld_before, model.label_decoder_parameters()))
    ae_before = [p.detach().clone() for p in model.autoencoder_parameters()]
    model.zero_grad()
    opt = torch.optim.SGD(model.label_decoder_parameters(), lr=0.1)
    F.cross_entropy(model(x).logits, labels).backward()
    opt.step()
    assert all(torch.equal(a, b) for a, b in zip(ae_before, model.autoencoder_parameters()))


def _recipe_module():
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "segmenter_recipe.py"
    spec = importlib.util.spec_from_file_location("segmenter_recipe", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, mod)  # dataclasses look their module up here
    spec.loader.exec_module(mod)
    return mod


def test_recipe_dim_selection_drops_the_named_dims_in_frame_major_layout():
    pytest.importorskip("pandas")
    sr = _recipe_module()
    assert sr.parse_dims("") == ()
    assert sr.parse_dims("24-26") == (24, 25, 26)
    assert sr.parse_dims("6-8, 15-16,7") == (6, 7, 8, 15, 16)
    n = 12
    rng = np.random.default_rng(0)
    fr = sr.Frames(state=rng.normal(size=(n, 27)).astype(np.float32),
                   feat=rng.normal(size=(n, 83)).astype(np.float32),
                   label=np.zeros(n, dtype=np.int64), episode=np.zeros(n, dtype=np.int64),
                   sample=np.arange(n, dtype=np.int64))
    ch = sr.Channels(True, True, True, sr.parse_dims("6-8,15-42"), sr.parse_dims("24-26"))
    nf, ns = 83 - 12 - 3 - 28, 27 - 3
    assert len(ch.feat_dims()) == nf and len(ch.state_dims()) == ns and ch.frame_width() == nf + ns
    assert not set(ch.feat_dims()) & {6, 7, 8, 15, 42, 71, 82}
    ch.fit(fr, np.arange(n), 1e-3)
    rows = sr.window_rows(fr.episode, np.arange(4, 10), sr.OFFSETS_IN, clamp=False)
    w = sr.to_frame_major(ch.windows(fr, rows), ch)
    assert w.shape == (6, 3 * (nf + ns))
    # frame j of the window = [kept features(t+o_j), kept state(t+o_j)], z-scored
    for j, o in enumerate(sr.OFFSETS_IN):
        t = np.arange(4, 10) + o
        f = (fr.feat[t][:, ch.feat_dims()] - ch.feat_mean) / ch.feat_std
        s = (fr.state[t][:, ch.state_dims()] - ch.state_mean) / ch.state_std
        np.testing.assert_allclose(w[:, j * (nf + ns):(j + 1) * (nf + ns)], np.concatenate([f, s], 1), rtol=1e-5)


def test_dropout_is_inverted_dropout_on_uniform_noise():
    """The segmenter's CPU dropout keeps each value with probability 1 - p, scaled by 1 / (1 - p),
    so its mean is the input's; in eval mode (and so in the frozen acting graph) it is the identity."""
    torch.manual_seed(0)
    drop, x = Dropout(0.2), torch.full((512, 512), 3.0)
    y = drop.train()(x)
    kept = y != 0
    assert abs(kept.float().mean().item() - 0.8) < 0.005
    assert torch.allclose(y[kept], torch.full_like(y[kept], 3.0 / 0.8))
    assert abs(y.mean().item() - 3.0) < 0.02
    assert torch.equal(drop.eval()(x), x)
    assert not torch.equal(drop.train()(x), y)  # a fresh mask every call


def _recipe_frames(sr, n: int, episodes: int, seed: int, keys: dict[int, str] | None = None):
    rng = np.random.default_rng(seed)
    episode = np.repeat(np.arange(episodes), n // episodes).astype(np.int64)
    within = np.arange(n) % (n // episodes)  # released windows: t - 4 and t + 2 inside the episode
    return sr.Frames(state=rng.normal(size=(n, 27)).astype(np.float32), feat=rng.normal(size=(n, 83)).astype(np.float32),
                     label=rng.integers(0, 20, n).astype(np.int64), episode=episode,
                     sample=np.where((within >= 4) & (within <= n // episodes - 3), np.arange(n), -1).astype(np.int64),
                     keys=keys or {})


def test_recipe_pose_columns_and_unlabelled_recordings():
    """The bench's absolute-pose columns are EE rotation + fingertip poses + EE position, and
    `unlabelled_recordings` appends the named recordings' windows with the ignored label -100."""
    pytest.importorskip("pandas")
    sr = _recipe_module()
    ch = sr.Channels(True, True, True)
    feat, state = ch.feat_dims(), ch.state_dims()
    cols = ch.pose_columns()
    named = [("feat", feat[c]) if c < len(feat) else ("state", state[c - len(feat)]) for c in cols]
    assert sorted(d for k, d in named if k == "feat") == [6, 7, 8, *range(15, 43)]
    assert sorted(d for k, d in named if k == "state") == [24, 25, 26]
    prim = _recipe_frames(sr, 40, 4, 0)
    lh = _recipe_frames(sr, 30, 3, 1, keys={0: "LH_1", 1: "LH_4", 2: "LH_6"})  # dev, test, dev
    mask = np.ones(40, dtype=bool)
    plain = sr.build_data(prim, lh, sr.Channels(True, True, True), sr.Recipe(), mask)
    joined = sr.build_data(prim, lh, sr.Channels(True, True, True), sr.Recipe(unlabelled_recordings="dev"), mask)
    assert joined.n_primitive == plain.n_primitive == len(plain.x)
    extra = slice(joined.n_primitive, None)
    np.testing.assert_array_equal(joined.x[extra], np.concatenate([plain.lh["LH_1"][0], plain.lh["LH_6"][0]]))
    assert (joined.label[extra] == -100).all() and len(joined.label) == len(joined.x) == len(joined.y_next) == plain.n_primitive + 20
    with pytest.raises(ValueError, match="speed-prob"):
        sr.build_data(prim, lh, sr.Channels(True, True, True), sr.Recipe(unlabelled_recordings="dev", speed_prob=0.5), mask)
    # offsets of std 0 leave their columns alone; the others move by one offset for all 3 frames
    w = plain.frame_w
    std = torch.zeros(w)
    std[torch.from_numpy(cols)] = 1.0
    x = torch.zeros(5, 3 * w)
    out, _ = sr.augment(x, None, w, sr.Recipe(scale_noise=0.0, input_noise=0.0), torch.Generator().manual_seed(0), std)
    frames = out.view(5, 3, w)
    other = np.setdiff1d(np.arange(w), cols)
    assert (frames[:, :, other] == 0).all() and (frames[:, :, cols] != 0).all()
    assert torch.equal(frames[:, 0], frames[:, 2])
