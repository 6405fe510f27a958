"""Check `lerobot_dexskills.features` against the released frames and print a table.

Inputs a new recording provides (state, EE rotation vector, fingertip poses) are taken
from the release; the derived dims are recomputed and compared with the released ones in
the module's output form (fingertip quaternions canonical, `canonical_fingertip_quaternions`):

* long-horizon recordings (`LH_dataset`, time-ordered): frame 0 of consecutive samples is
  the 20 Hz series; every dim is recomputed over the whole recording, samples t >= 6
  (full 6-sample history) and t < 6 (history padded with the first sample) reported apart;
* primitive windows (`dataset`): a window and its target together hold samples
  t+2, t, t-2, t-4, so the velocities of the target's frame 0 (t+2, lag 6 -> t-4) are
  checked in every window without rebuilding episodes.

Run: DEXSKILLS_DATA=/path/to/dexskills python examples/verify_features.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from conversions.release import default_release_dir
from lerobot_dexskills.features import canonical_fingertip_quaternions, compute_features, raw_from_release
from lerobot_dexskills.layout import (
    FEAT_EE_ANGVEL, FEAT_EE_DIR, FEAT_EE_ROTVEC, FEAT_EE_VEL, FEAT_FINGERTIP_POSE, FEAT_FINGERTIP_VEL,
    FEAT_POS_LOGCOV, FEAT_UNUSED, FEAT_VEL_LOGCOV, FEATURE_DIM, STATE_DIM,
)

DATA = default_release_dir()
GROUPS = {
    "ee_dir 0-2": FEAT_EE_DIR, "ee_vel 3-5": FEAT_EE_VEL, "ee_rotvec 6-8 (input)": FEAT_EE_ROTVEC,
    "ee_angvel 9-11": FEAT_EE_ANGVEL, "unused 12-14": FEAT_UNUSED,
    "fingertip_pose 15-42 (input)": FEAT_FINGERTIP_POSE, "fingertip_vel 43-70": FEAT_FINGERTIP_VEL,
    "pos_logcov 71-76": FEAT_POS_LOGCOV, "vel_logcov 77-82": FEAT_VEL_LOGCOV,
}
TOL, LOOSE = 1e-6, 1e-3


def lh_series(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Released state [T+4,27] and features [T+4,83] of one long-horizon recording: samples
    -4..-1 (older frames of the first two windows, before the recording) then frame 0 of each."""
    d = torch.load(path, weights_only=True)
    s, f = d["state_input"].numpy(), d["feature_input"].numpy()
    older = [2, 2, 1, 1]  # sample -4, -3, -2, -1 = frame 2 of window 0, 1, frame 1 of window 0, 1
    series = []
    for x, dim in ((s, STATE_DIM), (f, FEATURE_DIM)):
        before = [x[i % 2, j * dim:(j + 1) * dim] for i, j in enumerate(older)]
        series.append(np.concatenate([before, x[:, :dim]]))
    return series[0], series[1]


def lh_errors() -> dict[str, np.ndarray]:
    """|recomputed - released| per sample and feature dim, split by available history."""
    full, start, state_err = [], [], []
    for path in sorted((DATA / "LH_dataset").glob("data_*.pt")):
        state, feat = lh_series(path)
        released = canonical_fingertip_quaternions(feat.astype(np.float64))  # the module's output form
        # with samples -4..-1 as history, samples 2.. have their full 6-sample history
        _, with_history = compute_features(raw_from_release(state, feat))
        full.append(np.abs(with_history - released)[6:])
        # a fresh start at sample 0 (what a new recording gets): samples 0..5 padded
        new_state, new_feat = compute_features(raw_from_release(state[4:], feat[4:]))
        start.append(np.abs(new_feat - released[4:])[:6])
        state_err.append(np.abs(new_state - state[4:]))
    return {"full": np.concatenate(full), "start": np.concatenate(start), "state": np.concatenate(state_err)}


def primitive_errors() -> dict[str, np.ndarray]:
    """|recomputed - released| of the lag-6 velocities in every primitive window's target frame 0."""
    ee, angvel, tip, direction = [], [], [], []
    for path in sorted((DATA / "dataset").glob("data_*.pt")):
        d = torch.load(path, weights_only=True)
        s_in, s_out = d["state_input"].numpy(), d["state_output"].numpy()
        f_in, f_out = d["feature_input"].numpy(), d["feature_output"].numpy()
        # a 7-sample series per window: sample 0 = t-4 (input frame 2), sample 6 = t+2 (output frame 0)
        state = np.zeros((len(s_in), 7, STATE_DIM))
        feat = np.zeros((len(s_in), 7, FEATURE_DIM))
        state[:, 0], feat[:, 0] = s_in[:, 2 * STATE_DIM:], f_in[:, 2 * FEATURE_DIM:]
        state[:, 1:], feat[:, 1:] = s_out[:, None, :STATE_DIM], f_out[:, None, :FEATURE_DIM]
        f_out = canonical_fingertip_quaternions(f_out[:, :FEATURE_DIM].astype(np.float64))
        for w in range(len(s_in)):
            _, new = compute_features(raw_from_release(state[w], feat[w]))
            ee.append(np.abs(new[6, FEAT_EE_VEL] - f_out[w, FEAT_EE_VEL]))
            angvel.append(np.abs(new[6, FEAT_EE_ANGVEL] - f_out[w, FEAT_EE_ANGVEL]))
            tip.append(np.abs(new[6, FEAT_FINGERTIP_VEL] - f_out[w, FEAT_FINGERTIP_VEL]))
            direction.append(np.abs(new[6, FEAT_EE_DIR] - f_out[w, FEAT_EE_DIR]))
    return {"ee_dir 0-2": np.array(direction), "ee_vel 3-5": np.array(ee), "ee_angvel 9-11": np.array(angvel),
            "fingertip_vel 43-70": np.array(tip)}


HEADER = f"| dims | max abs err | frac <= {TOL:g} | frac <= {LOOSE:g} | values |\n|---|---|---|---|---|"


def row(name: str, err: np.ndarray) -> str:
    fractions = f"{np.mean(err <= TOL):.4f} | {np.mean(err <= LOOSE):.4f}"
    return f"| {name} | {err.max():.3g} | {fractions} | {err.size} |"


def main() -> None:
    lh = lh_errors()
    print(f"Long-horizon recordings ({len(lh['state'])} samples), convention 'release'")
    print(f"\nsamples t >= 2, full history (samples -4..-1 from the first windows)\n{HEADER}")
    print(row("state 0-26", lh["state"]))
    for name, sl in GROUPS.items():
        print(row(name, lh["full"][:, sl]))
    print(f"\nsamples 0..5 of a fresh start (history padded with sample 0)\n{HEADER}")
    for name, sl in GROUPS.items():
        print(row(name, lh["start"][:, sl]))
    prim = primitive_errors()
    print(f"\nPrimitive windows: target frame 0 against the lag-6 sample in the input window\n{HEADER}")
    for name, err in prim.items():
        print(row(name, err))


if __name__ == "__main__":
    main()
