"""Skill bank vs one monolithic MLP: held-out-demonstration action MSE per skill.

    python benchmarks/bench_skill_bank.py --primitives OUT/converted/primitives [--epochs 60]

Every 5th demonstration of each skill (by episode order) is held out. Both models see the same
observation (`observation.state`, z-scored with training statistics, constant dims guarded as
the policy's processor does) and predict the z-scored action with MSE: the policy's `SkillBank` (one MLP per skill,
trained only on that skill's frames) against a single MLP of the same width trained on all
frames. Prints a table of held-out MSE per skill (in normalised action units).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig
from lerobot_dexskills.policies.dexskills.modeling_dexskills import SkillBank
from lerobot_dexskills.policies.dexskills.processor_dexskills import guard_constant_dims
from lerobot_dexskills.skills import NUM_SKILLS, SKILLS


def load(root: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    df = pd.concat([pd.read_parquet(p) for p in sorted((root / "data").glob("*/*.parquet"))], ignore_index=True)
    return (np.stack(df["observation.state"].to_numpy()), np.stack(df["action"].to_numpy()),
            df["skill.index"].to_numpy(), df["episode_index"].to_numpy())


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
    args = parser.parse_args()
    torch.manual_seed(args.seed)
    obs, act, skill, episode = load(args.primitives)
    held_out = np.zeros(len(obs), dtype=bool)
    for s in range(NUM_SKILLS):
        eps = np.unique(episode[skill == s])
        held_out |= np.isin(episode, eps[4::5])
    floor = DexSkillsConfig.normalization_std_floor
    stats = guard_constant_dims({k: {"mean": v.mean(0), "std": v.std(0)} for k, v in (("obs", obs[~held_out]), ("act", act[~held_out]))}, floor)
    (mean_o, std_o), (mean_a, std_a) = ((stats[k]["mean"], stats[k]["std"]) for k in ("obs", "act"))
    x = torch.tensor((obs - mean_o) / std_o, dtype=torch.float32)
    y = torch.tensor((act - mean_a) / std_a, dtype=torch.float32)
    s = torch.tensor(skill)
    train, test = torch.from_numpy(~held_out), torch.from_numpy(held_out)
    hidden = DexSkillsConfig.skill_bank_hidden_dims
    bank = fit(SkillBank(NUM_SKILLS, x.shape[1], hidden, y.shape[1]), x[train], y[train], s[train], args.epochs, args.seed)
    mono = fit(SkillBank(1, x.shape[1], hidden, y.shape[1]), x[train], y[train], torch.zeros_like(s[train]), args.epochs, args.seed)
    with torch.no_grad():
        err_bank = ((bank(x[test], s[test]) - y[test]) ** 2).mean(1).numpy()
        err_mono = ((mono(x[test], torch.zeros_like(s[test])) - y[test]) ** 2).mean(1).numpy()
    st = skill[held_out]
    print(f"Held-out action MSE (normalised units), {int(held_out.sum())} frames of "
          f"{len(np.unique(episode[held_out]))} held-out demonstrations, {args.epochs} epochs\n")
    print("| skill | held-out frames | skill bank | monolithic MLP |\n|---|---|---|---|")
    for sk in SKILLS:
        m = st == sk.index
        if m.any():
            print(f"| {sk.paper_name} | {int(m.sum())} | {err_bank[m].mean():.3f} | {err_mono[m].mean():.3f} |")
    print(f"| **all** | {len(st)} | {err_bank.mean():.3f} | {err_mono.mean():.3f} |")


if __name__ == "__main__":
    main()
