"""Skill bank vs one monolithic MLP: held-out-demonstration action MSE per skill.

    python benchmarks/bench_skill_bank.py --primitives OUT/converted/primitives [--epochs 60] [--bank-keys K1,K2]

Every 5th demonstration of each skill (by episode order) is held out. Both models see the policy's
skill-bank observation (`config.bank_keys`: for the release, `observation.state` and the kept
`observation.haptic_features` dims, and the phase in the skill), normalised by the policy's own preprocessor with training
statistics, and predict the normalised action with MSE: the policy's `SkillBank` (one MLP per
skill, trained only on that skill's frames) against a single MLP of the same width trained on all
frames. Frames that are not released samples (`release.sample_index == -1`, rebuilt with a
repeated action) are left out of training and scoring, as the policy's loss leaves them out.
Prints a table of held-out MSE per skill (in normalised action units).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.datasets.lerobot_dataset import LeRobotDatasetMetadata
from lerobot_dexskills.policies.dexskills.configuration_dexskills import HAPTIC_FEATURES, STATE, DexSkillsConfig
from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy, SkillBank
from lerobot_dexskills.policies.dexskills.processor_dexskills import make_dexskills_pre_post_processors
from lerobot_dexskills.skills import NUM_SKILLS, SKILLS

KEYS = (STATE, HAPTIC_FEATURES, "action")


def load(root: Path) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Columns, skill, episode, whether a released sample, and each frame's time in its episode (s)."""
    df = pd.concat([pd.read_parquet(p) for p in sorted((root / "data").glob("*/*.parquet"))], ignore_index=True)
    sample = np.asarray(df["release.sample_index"].tolist()).reshape(len(df), -1)[:, 0]
    return ({k: np.stack(df[k].to_numpy()).astype(np.float32) for k in KEYS}, df["skill.index"].to_numpy(),
            df["episode_index"].to_numpy(), sample >= 0, df["timestamp"].to_numpy().astype(np.float32))


def fit(model: SkillBank, x: torch.Tensor, y: torch.Tensor, skills: torch.Tensor, epochs: int, seed: int) -> SkillBank:
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.AdamW(model.parameters(), lr=1e-3, weight_decay=1e-4)
    for _ in range(epochs):
        for rows in torch.randperm(len(x), generator=gen).split(256):
            loss = torch.nn.functional.mse_loss(model(x[rows], skills[rows]), y[rows])
            opt.zero_grad()
            loss.backward()
            opt.step()
    return model.eval()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--primitives", required=True, type=Path)
    parser.add_argument("--epochs", type=int, default=60)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--bank-keys", default=None, help="comma-separated skill-bank inputs (default: the policy's default)")
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    data, skill, episode, released, timestamp = load(args.primitives)
    held_out = np.zeros(len(skill), dtype=bool)
    for s in range(NUM_SKILLS):
        eps = np.unique(episode[skill == s])
        held_out |= np.isin(episode, eps[4::5])
    cfg = DexSkillsConfig(device="cpu", skill_bank_keys=tuple(args.bank_keys.split(",")) if args.bank_keys else None)
    cfg.input_features = {k: PolicyFeature(FeatureType.STATE, data[k].shape[1:]) for k in (STATE, HAPTIC_FEATURES)}
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, data["action"].shape[1:])}
    fit_rows = ~held_out & released
    stats = {k: {"mean": v[fit_rows].mean(0), "std": v[fit_rows].std(0)} for k, v in data.items()}
    pre, _ = make_dexskills_pre_post_processors(cfg, stats)
    batch = pre({k: torch.from_numpy(v) for k, v in data.items()})
    # The policy's own bank observation: its phase needs the skills' median durations (dataset metadata).
    policy = DexSkillsPolicy(cfg, dataset_meta=LeRobotDatasetMetadata("local/primitives", root=args.primitives))
    s = torch.tensor(skill)
    x, y = policy._bank_obs(batch, policy._phase(torch.from_numpy(timestamp) * cfg.fps, s)), batch["action"]
    train, test = torch.from_numpy(fit_rows), torch.from_numpy(held_out & released)
    hidden = cfg.skill_bank_hidden_dims
    bank = fit(SkillBank(NUM_SKILLS, x.shape[1], hidden, y.shape[1]), x[train], y[train], s[train], args.epochs, args.seed)
    mono = fit(SkillBank(1, x.shape[1], hidden, y.shape[1]), x[train], y[train], torch.zeros_like(s[train]), args.epochs, args.seed)
    with torch.no_grad():
        err_bank = ((bank(x[test], s[test]) - y[test]) ** 2).mean(1).numpy()
        err_mono = ((mono(x[test], torch.zeros_like(s[test])) - y[test]) ** 2).mean(1).numpy()
    st = skill[held_out & released]
    print(f"Held-out action MSE (normalised units), {len(st)} released frames of {len(np.unique(episode[held_out]))} "
          f"held-out demonstrations, inputs {list(cfg.bank_keys)} ({x.shape[1]} dims), {args.epochs} epochs\n")
    print("| skill | held-out frames | skill bank | monolithic MLP |\n|---|---|---|---|")
    for sk in SKILLS:
        m = st == sk.index
        if m.any():
            print(f"| {sk.paper_name} | {int(m.sum())} | {err_bank[m].mean():.3f} | {err_mono[m].mean():.3f} |")
    print(f"| **all** | {len(st)} | {err_bank.mean():.3f} | {err_mono.mean():.3f} |")


if __name__ == "__main__":
    main()
