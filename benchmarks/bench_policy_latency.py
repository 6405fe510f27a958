"""`select_action` latency on one CPU core: dexskills (both modes) beside LeRobot's ACT.

    python benchmarks/bench_policy_latency.py [--calls 10000] [--policy PATH [--dataset ROOT]]

Every call gets one new frame (batch 1), as `lerobot-eval` sends them; ACT is state-only
(`observation.state` + `observation.environment_state`, which it requires without cameras)
with `n_action_steps=1`, so every call runs its network. Each policy is timed alone and with its
pre/post-processors (LeRobot's pipelines: batching, device, normalisation; dexskills' scale floor),
which `lerobot-eval` and the robot run around every call; dexskills also with its segmenter in
float32 (`--policy.int8_acting=false`) instead of the default int8. Untrained weights time the
same as trained ones; pass `--policy` to time a checkpoint instead (random frames then go through
its real statistics, and the clipping they provoke logs a warning per call). Prints p50 / p99 /
mean in ms. With `--policy` and `--dataset` (a LeRobot dataset with the policy's inputs and
`skill.index`, e.g. the converted long-horizon recordings), also what int8 costs: every episode
acted on frame by frame in `recognise` mode, the skill each frame gets with float32 and with int8.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy

from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig
from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy

STATE = PolicyFeature(FeatureType.STATE, (27,))
ACTION = PolicyFeature(FeatureType.ACTION, (9,))


def dexskills(mode: str, path: str | None, int8: bool = True) -> DexSkillsPolicy:
    if path:
        policy = DexSkillsPolicy.from_pretrained(path)
        policy.config.mode, policy.config.plan, policy.config.int8_acting = mode, "reach,grasp,lift_with_grasp", int8
        return policy
    cfg = DexSkillsConfig(device="cpu", mode=mode, plan="reach,grasp,lift_with_grasp", int8_acting=int8)
    cfg.input_features = {"observation.state": STATE, "observation.haptic_features": PolicyFeature(FeatureType.STATE, (83,))}
    cfg.output_features = {"action": ACTION}
    return DexSkillsPolicy(cfg)


def act() -> ACTPolicy:
    cfg = ACTConfig(device="cpu", n_action_steps=1)
    cfg.input_features = {"observation.state": STATE, "observation.environment_state": PolicyFeature(FeatureType.ENV, (83,))}
    cfg.output_features = {"action": ACTION}
    return ACTPolicy(cfg)


def processors(policy, path: str | None):
    """The policy's pre/post-processors: a checkpoint's own, else built with unit statistics."""
    from lerobot.policies.factory import make_pre_post_processors

    if path:
        return make_pre_post_processors(policy.config, pretrained_path=path,
                                        preprocessor_overrides={"device_processor": {"device": "cpu"}})
    stats = {k: {"mean": torch.zeros(ft.shape), "std": torch.ones(ft.shape)}
             for k, ft in {**policy.config.input_features, **policy.config.output_features}.items()}
    return make_pre_post_processors(policy.config, dataset_stats=stats)


def time_calls(policy, frames: list[dict], calls: int, pipelines=None) -> np.ndarray:
    pre, post = pipelines or (lambda x: x, lambda x: x)
    policy.eval()
    policy.reset()
    with torch.inference_mode():
        for f in frames[:100]:  # warm-up
            post(policy.select_action(pre(f)))
    policy.reset()
    out = np.empty(calls)
    with torch.inference_mode():
        for i in range(calls):
            f = frames[i % len(frames)]
            t = time.perf_counter()
            post(policy.select_action(pre(f)))
            out[i] = time.perf_counter() - t
    return out * 1e3


def recognised(policy, pipelines, frames: dict[str, torch.Tensor]) -> np.ndarray:
    """The skill `select_action` recognises at each frame, episode by episode (batch 1)."""
    pre, _ = pipelines
    policy.eval()
    out = []
    with torch.inference_mode():
        for ep in torch.unique(frames["episode_index"]).tolist():
            policy.reset()
            for i in (frames["episode_index"] == ep).nonzero().flatten().tolist():
                policy.select_action(pre({k: frames[k][i][None] for k in policy.config.acting_keys}))
                out.append(policy.current_skill[0].index)
    return np.array(out)


def int8_agreement(path: str, root: str) -> str:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    policy = dexskills("recognise", path)
    columns = [*policy.config.acting_keys, "skill.index", "episode_index"]
    frames = LeRobotDataset("local/agreement", root=root).hf_dataset.with_format("torch", columns=columns)[:]
    truth = frames["skill.index"].numpy()
    policy.config.int8_acting = False
    exact = recognised(policy, processors(policy, path), frames)
    policy.config.int8_acting = True
    int8 = recognised(policy, processors(policy, path), frames)
    return (f"online recognition, {len(truth)} frames of {root}: the same skill with int8 as with float32 on "
            f"{np.mean(exact == int8):.2%} of frames; accuracy float32 {np.mean(exact == truth):.4f}, int8 {np.mean(int8 == truth):.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--calls", type=int, default=10_000)
    parser.add_argument("--policy", help="a saved dexskills policy to time instead of untrained weights")
    parser.add_argument("--dataset", help="with --policy: a dataset root to measure int8's online recognition on")
    args = parser.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    frames = [{"observation.state": torch.randn(1, 27), "observation.haptic_features": torch.randn(1, 83)} for _ in range(512)]
    act_frames = [{"observation.state": f["observation.state"], "observation.environment_state": f["observation.haptic_features"]} for f in frames]
    plan, recognise, act_policy = dexskills("plan", args.policy), dexskills("recognise", args.policy), act()
    plan32, recognise32 = dexskills("plan", args.policy, int8=False), dexskills("recognise", args.policy, int8=False)
    rows = [
        ("dexskills plan (auto transitions)", time_calls(plan, frames, args.calls)),
        ("dexskills plan + processors", time_calls(plan, frames, args.calls, processors(plan, args.policy))),
        ("dexskills plan + processors, float32 (int8_acting=false)", time_calls(plan32, frames, args.calls, processors(plan32, args.policy))),
        ("dexskills recognise", time_calls(recognise, frames, args.calls)),
        ("dexskills recognise + processors", time_calls(recognise, frames, args.calls, processors(recognise, args.policy))),
        ("dexskills recognise + processors, float32 (int8_acting=false)", time_calls(recognise32, frames, args.calls, processors(recognise32, args.policy))),
        ("ACT state-only, n_action_steps=1", time_calls(act_policy, act_frames, args.calls)),
        ("ACT + processors", time_calls(act_policy, act_frames, args.calls, processors(act_policy, None))),
    ]
    print(f"select_action latency, 1 CPU thread, batch 1, {args.calls} calls (target: dexskills p99 <= 1 ms with its processors, issue 14)\n")
    print("| policy | p50 ms | p99 ms | mean ms |\n|---|---|---|---|")
    for name, ms in rows:
        print(f"| {name} | {np.percentile(ms, 50):.3f} | {np.percentile(ms, 99):.3f} | {ms.mean():.3f} |")
    if args.policy and args.dataset:
        print("\n" + int8_agreement(args.policy, args.dataset))


if __name__ == "__main__":
    main()
