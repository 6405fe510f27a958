"""Training-recipe experiments for the DexSkills haptic segmenter (paper Table III).

Loads the converted LeRobot datasets (primitive demonstrations for training, long-horizon
recordings for evaluation) with pandas, builds the paper's windows in memory by index
arithmetic, trains `HapticSegmenter` and scores it with the package's pinned protocol:
per-frame softmax over each recording, `smooth_offline` (look-ahead sum over 30 samples),
labelled frames only, metrics pooled over recordings (`pooled_and_per_episode`).

Windows (20 fps): input at frame t = frames [t-4, t-2, t], flattened as
[features(t-4), features(t-2), features(t), state(t-4), state(t-2), state(t)] (the authors'
order); the auto-regressive target is the window 0.1 s later, frames [t-2, t, t+2].
Training uses the primitive frames with `release.sample_index >= 0` (the released windows;
t-4 and t+2 always exist inside their episode). On a recording, frames before the start are
clamped to frame 0.

Normalisation: per-dimension z-score with mean / std over the primitive training frames
only; std is floored at `--std-floor` so zero-variance dims (feature dims 12-14; state
dim 12 is near-constant) map to ~0 rather than blowing up.

Protocol: recipe choices may look only at the dev recordings (LH_1, LH_6, LH_9, LH_12,
LH_18) and at held-out primitive demonstrations (`--holdout`); the test recordings
(LH_4, LH_7, LH_10, LH_15, LH_20) are for reporting. No checkpoint selection: the model
after the last epoch is scored.

A research bench beside the policy (same network, same metrics, a faster loop without the
skill bank); the policy's defaults carry the recipe it found.

Examples:
    python benchmarks/segmenter_recipe.py --variant dexskills --seeds 0 1 2
    python benchmarks/segmenter_recipe.py --variant all --seeds 0       # Table III
    python benchmarks/segmenter_recipe.py --drop-logcov 0 --seeds 0     # keep dims 71-82
    python benchmarks/segmenter_recipe.py --speed-prob 0.5 --seeds 0 1 2 --splits dev   # speed jitter
    python benchmarks/segmenter_recipe.py --seeds 0 1 2 --ensemble      # + the 3 seeds' mean probabilities
    python benchmarks/segmenter_recipe.py --pose-offset-noise 0.8 --seeds 0 1       # stronger shift on absolute poses
    python benchmarks/segmenter_recipe.py --unlabelled-recordings dev --seeds 0 1   # transductive: dev frames, no labels
"""

from __future__ import annotations

import argparse
import json
import math
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
import torch
import torch.nn.functional as F

from lerobot_dexskills.evaluation.metrics import pooled_and_per_episode
from lerobot_dexskills.evaluation.paper import DEV_RECORDINGS, TEST_RECORDINGS
from lerobot_dexskills.evaluation.paper import TABLE_III as PAPER
from lerobot_dexskills.evaluation.smoothing import smooth_offline
from lerobot_dexskills.policies.dexskills.segmenter import HapticSegmenter
from lerobot_dexskills.skills import NUM_SKILLS

DEV, TEST = DEV_RECORDINGS, TEST_RECORDINGS
OFFSETS_IN = (-4, -2, 0)  # input window frames relative to t
OFFSETS_NEXT = (-2, 0, 2)  # the window 0.1 s later
LOGCOV = slice(71, 83)  # feature dims that cannot be recomputed for new recordings
POSE_FEATURE_DIMS = np.r_[6:9, 15:43]  # EE rotation vector, fingertip poses (position + quaternion)
POSE_STATE_DIMS = np.r_[24:27]  # EE position
VELOCITY_DIMS = np.r_[3:6, 9:12, 43:71]  # feature dims that scale with the speed of a motion

VARIANTS = tuple(PAPER)  # the policy's variant names
FRAME_KEYS = ("accuracy", "precision", "recall", "f1", "mean_iou")


# ----------------------------------------------------------------------------- data


@dataclass
class Frames:
    """Per-frame arrays of one converted dataset, rows sorted by (episode, frame)."""

    state: np.ndarray  # [N, 27]
    feat: np.ndarray  # [N, 83]
    label: np.ndarray  # [N] skill.index (-1 unlabelled)
    episode: np.ndarray  # [N]
    sample: np.ndarray  # [N] release.sample_index
    keys: dict[int, str] = field(default_factory=dict)  # episode -> recording key (long-horizon)


def load_frames(root: Path) -> Frames:
    df = pd.read_parquet(root / "data", columns=[
        "observation.state", "observation.haptic_features", "skill.index", "episode_index",
        "frame_index", "release.sample_index", "task_index"])
    df = df.sort_values(["episode_index", "frame_index"], kind="stable").reset_index(drop=True)
    keys: dict[int, str] = {}
    tasks_path = root / "meta" / "tasks.parquet"
    if tasks_path.exists():
        tasks = pd.read_parquet(tasks_path)
        task_of = {int(i): str(t) for t, i in zip(tasks.index, tasks["task_index"])}
        for ep, ti in df.groupby("episode_index")["task_index"].first().items():
            m = re.match(r"(LH_\d+):", task_of.get(int(ti), ""))
            if m:
                keys[int(ep)] = m.group(1)
    return Frames(
        state=np.stack(df["observation.state"].to_numpy()).astype(np.float32),
        feat=np.stack(df["observation.haptic_features"].to_numpy()).astype(np.float32),
        label=df["skill.index"].to_numpy().astype(np.int64),
        episode=df["episode_index"].to_numpy().astype(np.int64),
        sample=df["release.sample_index"].to_numpy().astype(np.int64),
        keys=keys,
    )


def window_rows(episode: np.ndarray, centre: np.ndarray, offsets: tuple[int, ...], clamp: bool) -> np.ndarray:
    """Row indices [len(centre), len(offsets)] of frames t+o inside t's episode.

    With clamp, frames before the episode's first row (or after its last) repeat the edge
    frame; without, every such frame must exist (asserted)."""
    starts = np.searchsorted(episode, episode, side="left")
    ends = np.searchsorted(episode, episode, side="right") - 1
    rows = centre[:, None] + np.asarray(offsets)[None, :]
    lo, hi = starts[centre][:, None], ends[centre][:, None]
    if clamp:
        return np.clip(rows, lo, hi)
    assert np.all((rows >= lo) & (rows <= hi)), "a window frame falls outside its episode"
    return rows


@dataclass
class Channels:
    """Which per-frame dims make up a window, and their normalisation."""

    use_feat: bool
    use_state: bool
    drop_logcov: bool
    drop_feat: tuple[int, ...] = ()  # extra feature dims left out (e.g. absolute poses)
    drop_state: tuple[int, ...] = ()  # state dims left out
    feat_mean: np.ndarray | None = None
    feat_std: np.ndarray | None = None
    state_mean: np.ndarray | None = None
    state_std: np.ndarray | None = None

    def feat_dims(self) -> np.ndarray:
        dims = np.arange(83)
        keep = ~np.isin(dims, self.drop_feat)
        if self.drop_logcov:
            keep &= (dims < LOGCOV.start) | (dims >= LOGCOV.stop)
        return dims[keep]

    def state_dims(self) -> np.ndarray:
        dims = np.arange(27)
        return dims[~np.isin(dims, self.drop_state)]

    def fit(self, fr: Frames, rows: np.ndarray, floor: float) -> Channels:
        f, s = fr.feat[rows][:, self.feat_dims()], fr.state[rows][:, self.state_dims()]
        self.feat_mean, self.feat_std = f.mean(0), np.maximum(f.std(0), floor)
        self.state_mean, self.state_std = s.mean(0), np.maximum(s.std(0), floor)
        return self

    def windows(self, fr: Frames, rows: np.ndarray) -> np.ndarray:
        """[len(rows), width] normalised flattened windows for row indices [n, 3]."""
        parts = []
        if self.use_feat:
            f = (fr.feat[:, self.feat_dims()] - self.feat_mean) / self.feat_std
            parts += [f[rows[:, j]] for j in range(rows.shape[1])]
        if self.use_state:
            s = (fr.state[:, self.state_dims()] - self.state_mean) / self.state_std
            parts += [s[rows[:, j]] for j in range(rows.shape[1])]
        return np.concatenate(parts, axis=1).astype(np.float32)

    def frame_width(self) -> int:
        return self.use_feat * len(self.feat_dims()) + self.use_state * len(self.state_dims())

    def pose_columns(self) -> np.ndarray:
        """Columns of a frame (frame-major layout) that hold absolute poses."""
        cols = []
        if self.use_feat:
            cols += list(np.flatnonzero(np.isin(self.feat_dims(), POSE_FEATURE_DIMS)))
        if self.use_state:
            offset = self.use_feat * len(self.feat_dims())
            cols += [offset + c for c in np.flatnonzero(np.isin(self.state_dims(), POSE_STATE_DIMS))]
        return np.asarray(cols, dtype=np.int64)


# ----------------------------------------------------------------------------- recipe


@dataclass
class Recipe:
    """The training recipe; defaults are the recipe chosen on the dev recordings."""

    epochs: int = 30
    batch_size: int = 1024
    lr: float = 2e-3
    weight_decay: float = 1e-4
    schedule: str = "cosine"  # "cosine" | "constant"
    warmup_epochs: float = 1.0
    dropout: float = 0.2
    pretrain_dropout: float = 0.0  # pretrained_ae: dropout in the autoencoder (label decoder: `dropout`)
    activation: str = "relu"
    norm: str | None = "layer"  # "layer" | "batch" | None ("none" on the CLI)
    label_smoothing: float = 0.1
    class_weighting: bool = False  # inverse-frequency CE weights
    mse_weight: float = 1.0
    input_noise: float = 0.1  # iid Gaussian on normalised inputs
    offset_noise: float = 0.3  # Gaussian offset per sample and dim, shared by the window's frames
    scale_noise: float = 0.1  # per sample and dim multiplicative jitter (1 + N(0, s)), shared by frames
    ema_decay: float = 0.0  # > 0: score an exponential moving average of the weights (per step)
    dim_dropout: float = 0.0  # per sample, each dim of the input window's frames set to 0 (the mean) with this probability
    speed_prob: float = 0.0  # per sample, probability of a window at another speed (frame stride from `speed_strides`)
    speed_strides: str = "1,3"  # alternative frame strides (the recorded one is 2): 1 = half speed, 3 = 1.5x
    speed_scale_velocity: bool = True  # scale the velocity dims with the speed
    std_floor: float = 1e-3
    drop_logcov: bool = True
    grad_clip: float = 1.0
    drop_feature_dims: str = ""  # e.g. "6-8,15-42" (EE rotation vector, fingertip poses)
    drop_state_dims: str = ""  # e.g. "24-26" (EE position)
    pose_offset_noise: float = 0.0  # > 0: the offset std of the absolute pose dims (EE position and rotation, fingertip poses) instead of offset_noise
    unlabelled_recordings: str = ""  # splits ("dev", "test", "all") whose recordings join training without labels (reconstruction loss only)


def parse_dims(spec: str) -> tuple[int, ...]:
    """'6-8,15-42' -> (6, 7, 8, 15, ..., 42); '' -> ()."""
    out: list[int] = []
    for part in filter(None, (p.strip() for p in spec.split(","))):
        lo, _, hi = part.partition("-")
        out += range(int(lo), int(hi or lo) + 1)
    return tuple(sorted(set(out)))


def set_threads() -> None:
    torch.set_num_threads(2)
    torch.set_num_interop_threads(1)


def lr_at(step: int, total: int, warmup: int, base: float, schedule: str) -> float:
    if step < warmup:
        return base * (step + 1) / warmup
    if schedule == "constant":
        return base
    return 0.5 * base * (1 + math.cos(math.pi * (step - warmup) / max(1, total - warmup)))


def augment(x: torch.Tensor, y: torch.Tensor | None, frame_w: int, r: Recipe, g: torch.Generator,
            offset_std: torch.Tensor | None = None):
    """Session-shift augmentation: a per-sample offset / scale shared by the window's 3 frames
    (applied identically to the target window), plus iid noise on the input only. `offset_std`:
    the offset's std per frame column (None: `r.offset_noise` for every column)."""
    b = x.shape[0]
    if r.offset_noise > 0 or r.scale_noise > 0:
        off = torch.randn(b, 1, frame_w, generator=g) * (r.offset_noise if offset_std is None else offset_std)
        sc = 1 + torch.randn(b, 1, frame_w, generator=g) * r.scale_noise if r.scale_noise > 0 else None
        xs = x.view(b, 3, frame_w)  # frame-major layout (see to_frame_major)
        xs = xs * sc + off if sc is not None else xs + off
        x = xs.reshape(b, -1)
        if y is not None and y.shape[1] == x.shape[1]:
            ys = y.view(b, 3, frame_w)
            ys = ys * sc + off if sc is not None else ys + off
            y = ys.reshape(b, -1)
    if r.input_noise > 0:
        x = x + torch.randn(x.shape, generator=g) * r.input_noise
    if r.dim_dropout > 0:
        keep = (torch.rand(b, 1, frame_w, generator=g) >= r.dim_dropout).float()
        x = (x.view(b, 3, frame_w) * keep).reshape(b, -1)
    return x, y


def to_frame_major(w: np.ndarray, ch: Channels) -> np.ndarray:
    """[features x3, state x3] -> [frame0 (feat, state), frame1, frame2] so frames are contiguous."""
    parts, off = [], 0
    groups = []
    if ch.use_feat:
        nf = len(ch.feat_dims())
        groups.append([w[:, off + j * nf: off + (j + 1) * nf] for j in range(3)])
        off += 3 * nf
    if ch.use_state:
        ns = len(ch.state_dims())
        groups.append([w[:, off + j * ns: off + (j + 1) * ns] for j in range(3)])
        off += 3 * ns
    for j in range(3):
        parts += [g[j] for g in groups]
    return np.concatenate(parts, axis=1)


VARIANT_SPEC = {
    # variant: (use_feat, use_state, target, use_decoder, training)
    "dexskills": (True, True, "next", True, "joint"),
    "pretrained_ae": (True, True, "next", True, "two_stage"),
    "feature_recovery": (True, True, "same", True, "joint"),
    "feature_encoder": (True, True, None, False, "joint"),
    "raw_haptic": (False, True, "next", True, "joint"),
    "calculated_features": (True, False, "next", True, "joint"),
}


@dataclass
class Data:
    x: np.ndarray
    y_next: np.ndarray
    label: np.ndarray
    demo: np.ndarray
    lh: dict[str, tuple[np.ndarray, np.ndarray]]  # key -> (windows, labels)
    frame_w: int
    speed_x: list[np.ndarray] = field(default_factory=list)  # per alternative stride: input windows
    speed_y: list[np.ndarray] = field(default_factory=list)  # ... and their targets
    pose_cols: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))  # absolute-pose columns of a frame
    n_primitive: int = 0  # rows of x from primitive windows; rows after them are unlabelled recording frames (label -100)


def build_data(prim: Frames, lh: Frames, ch: Channels, recipe: Recipe, train_mask: np.ndarray) -> Data:
    centre = np.flatnonzero(prim.sample >= 0)
    rows_in = window_rows(prim.episode, centre, OFFSETS_IN, clamp=False)
    rows_next = window_rows(prim.episode, centre, OFFSETS_NEXT, clamp=False)
    fit_rows = np.unique(rows_in[train_mask[centre]].ravel())  # frames seen by the training windows
    ch.fit(prim, fit_rows, recipe.std_floor)
    x = to_frame_major(ch.windows(prim, rows_in), ch)
    y = to_frame_major(ch.windows(prim, rows_next), ch)
    out = {}
    for ep, key in lh.keys.items():
        c = np.flatnonzero(lh.episode == ep)
        out[key] = (to_frame_major(ch.windows(lh, window_rows(lh.episode, c, OFFSETS_IN, clamp=True)), ch), lh.label[c])
    data = Data(x, y, prim.label[centre], prim.episode[centre], out, ch.frame_width(), pose_cols=ch.pose_columns(),
                n_primitive=len(centre))
    if recipe.unlabelled_recordings:
        if recipe.speed_prob > 0:
            raise ValueError("--unlabelled-recordings does not combine with --speed-prob (speed windows are built for primitives only)")
        keys = {k for split in recipe.unlabelled_recordings.split(",") for k in {"dev": DEV, "test": TEST, "all": DEV + TEST}[split]}
        extra = [(data.lh[key][0], to_frame_major(ch.windows(lh, window_rows(lh.episode, np.flatnonzero(lh.episode == ep), OFFSETS_NEXT, clamp=True)), ch))
                 for ep, key in lh.keys.items() if key in keys]
        data.x = np.concatenate([data.x, *(w for w, _ in extra)])
        data.y_next = np.concatenate([data.y_next, *(t for _, t in extra)])
        n_extra = len(data.x) - data.n_primitive
        data.label = np.concatenate([data.label, np.full(n_extra, -100)])  # cross_entropy's ignore_index
        data.demo = np.concatenate([data.demo, np.full(n_extra, -1)])
    if recipe.speed_prob > 0:
        for stride in parse_dims(recipe.speed_strides):
            fast = speed_scaled(prim, stride / 2 if recipe.speed_scale_velocity else 1.0)
            rin = window_rows(prim.episode, centre, (-2 * stride, -stride, 0), clamp=True)
            rnext = window_rows(prim.episode, centre, (-stride, 0, stride), clamp=True)
            data.speed_x.append(to_frame_major(ch.windows(fast, rin), ch))
            data.speed_y.append(to_frame_major(ch.windows(fast, rnext), ch))
    return data


def speed_scaled(fr: Frames, k: float) -> Frames:
    """The frames as if every motion ran k times faster: velocity dims scaled by k (poses
    and touch unchanged; the window's stride supplies the faster motion)."""
    feat = fr.feat.copy()
    feat[:, VELOCITY_DIMS] *= k
    return Frames(fr.state, feat, fr.label, fr.episode, fr.sample, fr.keys)


def train(model: HapticSegmenter, data: Data, idx: np.ndarray, r: Recipe, variant: str, seed: int,
          log_every: int = 0) -> float:
    _, _, target, use_decoder, mode = VARIANT_SPEC[variant]
    g = torch.Generator().manual_seed(seed + 1000)
    X = torch.from_numpy(data.x[idx])
    Y = torch.from_numpy((data.y_next if target == "next" else data.x)[idx]) if use_decoder else None
    L = torch.from_numpy(data.label[idx])
    SX = [torch.from_numpy(a[idx]) for a in data.speed_x]
    SY = [torch.from_numpy((a if target == "next" else sx)[idx]) for a, sx in zip(data.speed_y, data.speed_x)]
    weight = None
    offset_std = None
    if r.pose_offset_noise > 0:
        offset_std = torch.full((data.frame_w,), r.offset_noise)
        offset_std[torch.from_numpy(data.pose_cols)] = r.pose_offset_noise
    if r.class_weighting:
        counts = np.bincount(data.label[idx][data.label[idx] >= 0], minlength=NUM_SKILLS).astype(np.float64)
        w = np.where(counts > 0, counts.sum() / np.maximum(counts, 1) / (counts > 0).sum(), 0.0)
        weight = torch.tensor(w, dtype=torch.float32)
    n = len(idx)
    steps_per_epoch = math.ceil(n / r.batch_size)

    ema = (torch.optim.swa_utils.AveragedModel(model, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(r.ema_decay))
           if r.ema_decay > 0 else None)

    def run_stage(params, epochs: int, use_mse: bool, use_ce: bool, frozen_encoder: bool) -> None:
        opt = torch.optim.AdamW(params, lr=r.lr, weight_decay=r.weight_decay)
        total, warm = epochs * steps_per_epoch, int(r.warmup_epochs * steps_per_epoch)
        step = 0
        for ep in range(epochs):
            model.train()
            if frozen_encoder:
                model.encoder.eval(); model.residual.eval()
            perm = torch.randperm(n, generator=g)
            tot = 0.0
            for b in range(steps_per_epoch):
                bi = perm[b * r.batch_size:(b + 1) * r.batch_size]
                xb, yb = X[bi], Y[bi] if Y is not None else None
                if SX:  # swap in windows at another speed
                    pick = torch.rand(len(bi), generator=g)
                    for j, (sx, sy) in enumerate(zip(SX, SY)):
                        m = (pick >= j * r.speed_prob / len(SX)) & (pick < (j + 1) * r.speed_prob / len(SX))
                        xb = torch.where(m[:, None], sx[bi], xb)
                        if yb is not None:
                            yb = torch.where(m[:, None], sy[bi], yb)
                xb, yb = augment(xb, yb, data.frame_w, r, g, offset_std)
                for pg in opt.param_groups:
                    pg["lr"] = lr_at(step, total, warm, r.lr, r.schedule)
                if frozen_encoder:
                    with torch.no_grad():
                        lat = model.encode(xb)
                    logits = model.label_head(model.label_trunk(lat))
                    loss = F.cross_entropy(logits, L[bi], weight=weight, label_smoothing=r.label_smoothing)
                else:
                    out = model(xb)
                    loss = torch.zeros(())
                    if use_ce:
                        loss = loss + F.cross_entropy(out.logits, L[bi], weight=weight, label_smoothing=r.label_smoothing)
                    if use_mse and out.reconstruction is not None:
                        loss = loss + r.mse_weight * F.mse_loss(out.reconstruction, yb)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                if r.grad_clip > 0:
                    torch.nn.utils.clip_grad_norm_(params, r.grad_clip)
                opt.step()
                if ema is not None:
                    ema.update_parameters(model)
                step += 1
                tot += loss.item()
            if log_every and (ep + 1) % log_every == 0:
                print(f"    epoch {ep + 1}/{epochs} loss {tot / steps_per_epoch:.4f}", flush=True)

    t0 = time.perf_counter()
    if mode == "two_stage":
        ae = list(model.autoencoder_parameters())
        run_stage(ae, r.epochs, use_mse=True, use_ce=False, frozen_encoder=False)
        for p in ae:
            p.requires_grad_(False)
        run_stage(list(model.label_decoder_parameters()), r.epochs, use_mse=False, use_ce=True, frozen_encoder=True)
    else:
        run_stage(list(model.parameters()), r.epochs, use_mse=use_decoder, use_ce=True, frozen_encoder=False)
    if ema is not None:
        model.load_state_dict(ema.module.state_dict())
    return time.perf_counter() - t0


@torch.no_grad()
def predict_probs(model: HapticSegmenter, x: np.ndarray) -> np.ndarray:
    model.eval()
    out = []
    for i in range(0, len(x), 4096):
        out.append(torch.softmax(model(torch.from_numpy(x[i:i + 4096])).logits, dim=1))
    return torch.cat(out).numpy()


def recording_probs(model: HapticSegmenter, data: Data) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per recording: (unsmoothed softmax [T, 20], ground-truth labels [T])."""
    return {key: (predict_probs(model, x), y) for key, (x, y) in data.lh.items()}


def score(probs: dict[str, tuple[np.ndarray, np.ndarray]], window: int = 30) -> dict[str, dict]:
    """The pinned protocol on per-recording probabilities: pooled metrics per split."""
    preds = {key: (y, smooth_offline(p, window)[0]) for key, (p, y) in probs.items()}
    res = {}
    for name, keys in (("test", TEST), ("dev", DEV), ("all", DEV + TEST)):
        sel = {k: preds[k] for k in keys if k in preds}
        res[name] = pooled_and_per_episode(sel)["pooled"]
    return res


def holdout_mask(prim: Frames, frac: float, seed: int) -> np.ndarray:
    """Training mask over primitive frames: hold out `frac` of each skill's demonstrations."""
    mask = np.ones(len(prim.label), dtype=bool)
    if frac <= 0:
        return mask
    rng = np.random.default_rng(seed)
    eps = pd.DataFrame({"ep": prim.episode, "y": prim.label}).groupby("ep")["y"].first()
    for _, grp in eps.groupby(eps):
        demos = grp.index.to_numpy()
        k = max(1, int(round(frac * len(demos))))
        held = rng.choice(demos, size=k, replace=False)
        mask[np.isin(prim.episode, held)] = False
    return mask


def run_one(prim: Frames, lh: Frames, variant: str, r: Recipe, seed: int, holdout: float, log_every: int) -> dict:
    use_feat, use_state, target, use_decoder, _ = VARIANT_SPEC[variant]
    torch.manual_seed(seed)
    np.random.seed(seed)
    mask = holdout_mask(prim, holdout, seed=12345)  # same split for every seed
    ch = Channels(use_feat, use_state, r.drop_logcov, parse_dims(r.drop_feature_dims), parse_dims(r.drop_state_dims))
    data = build_data(prim, lh, ch, r, mask)
    centre_mask = mask[np.flatnonzero(prim.sample >= 0)]
    idx = np.r_[np.flatnonzero(centre_mask), np.arange(data.n_primitive, len(data.x))]
    d_in = data.x.shape[1]
    model = HapticSegmenter(d_in, d_in, NUM_SKILLS, dropout=r.dropout, activation=r.activation, norm=r.norm,
                            use_decoder=use_decoder,
                            autoencoder_dropout=r.pretrain_dropout if variant == "pretrained_ae" else None)
    wall = train(model, data, idx, r, variant, seed, log_every)
    probs = recording_probs(model, data)
    res = score(probs)
    res["wall_s"] = wall
    res["probs"] = probs
    if holdout > 0:
        held = np.flatnonzero(~centre_mask)
        p = predict_probs(model, data.x[held]).argmax(1)
        res["heldout_prim_acc"] = float(np.mean(p == data.label[held]))
    return res


def fmt(vals: list[float]) -> str:
    return f"{np.mean(vals):.3f}±{np.std(vals):.3f}" if len(vals) > 1 else f"{vals[0]:.3f}"


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data-root", type=Path, default=Path("outputs/converted"),
                    help="folder holding the converted primitives/ and long_horizon/ (./run pipeline writes outputs/converted)")
    ap.add_argument("--variant", default="dexskills", help=f"one of {VARIANTS}, a comma list, or 'all'")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--holdout", type=float, default=0.0, help="fraction of primitive demos held out per skill")
    ap.add_argument("--log-every", type=int, default=0)
    ap.add_argument("--json", type=Path, default=None, help="append one JSON line per run here")
    ap.add_argument("--tag", default="")
    ap.add_argument("--splits", default="dev", help="splits printed (comma list of dev, test, all); the default prints only the choosing split: ask for test or all explicitly, once a choice is made")
    ap.add_argument("--ensemble", action="store_true", help="also score the mean of the seeds' probabilities")
    defaults = Recipe()
    for name, val in vars(defaults).items():
        kind = type(val) if val is not None else str
        if kind is bool:
            ap.add_argument(f"--{name.replace('_', '-')}", type=int, default=int(val))
        else:
            ap.add_argument(f"--{name.replace('_', '-')}", type=kind, default=val)
    args = ap.parse_args(argv)
    set_threads()
    fields = {k: getattr(args, k) for k in vars(defaults)}
    for k, v in vars(defaults).items():
        if isinstance(v, bool):
            fields[k] = bool(fields[k])
    if fields["norm"] in ("none", "None", ""):
        fields["norm"] = None
    recipe = Recipe(**fields)
    variants = VARIANTS if args.variant == "all" else tuple(args.variant.split(","))
    prim = load_frames(args.data_root / "primitives")
    lh = load_frames(args.data_root / "long_horizon")
    print(f"recipe: {recipe}", flush=True)
    rows = []
    for variant in variants:
        runs = []
        for seed in args.seeds:
            res = run_one(prim, lh, variant, recipe, seed, args.holdout, args.log_every)
            runs.append(res)
            line = " ".join(f"{s}:acc={res[s]['accuracy']:.3f},iou={res[s]['mean_iou']:.3f}" for s in args.splits.split(","))
            extra = f" heldout_prim_acc={res['heldout_prim_acc']:.3f}" if "heldout_prim_acc" in res else ""
            print(f"[{args.tag}] {variant} seed={seed} {line}{extra} wall={res['wall_s']:.0f}s", flush=True)
            if args.json:
                with args.json.open("a") as fh:
                    fh.write(json.dumps({"tag": args.tag, "variant": variant, "seed": seed,
                                         "recipe": vars(recipe), **{k: v for k, v in res.items() if k != "probs"}}) + "\n")
        rows.append((variant, runs))
        if args.ensemble and len(runs) > 1:
            keys = runs[0]["probs"]
            mean = {k: (np.mean([r["probs"][k][0] for r in runs], axis=0), keys[k][1]) for k in keys}
            ens = score(mean)
            ens["wall_s"] = sum(r["wall_s"] for r in runs)
            rows.append((f"{variant}+ens{len(runs)}", [ens]))
    print("\nmean ± std over seeds", args.seeds, "(dev = LH_1,6,9,12,18; test = LH_4,7,10,15,20; all includes dev)")
    for split in args.splits.split(","):
        print(f"\n{split:5s} | {'variant':14s} | " + " | ".join(f"{k:11s}" for k in FRAME_KEYS) + " | edit        | wall s")
        for variant, runs in rows:
            cells = [fmt([r[split][k] for r in runs]) for k in FRAME_KEYS]
            print(f"{split:5s} | {variant:14s} | " + " | ".join(f"{c:11s}" for c in cells)
                  + f" | {fmt([r[split]['edit'] for r in runs]):11s} | {np.mean([r['wall_s'] for r in runs]):.0f}")
    print("\npaper Table III (20 recordings):")
    for variant, _ in rows:
        print(f"paper | {variant:14s} | " + " | ".join(f"{v:<11.2f}" for v in PAPER[variant.split('+')[0]]))


if __name__ == "__main__":
    main()
