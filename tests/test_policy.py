"""The dexskills policy in-process: config, forward, acting, normalisation guard, bad input."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from lerobot.configs.types import FeatureType, PolicyFeature

from lerobot_dexskills.layout import FEATURE_LAYOUT_VERSION, HAPTIC_KEY, VERSION_KEY
from lerobot_dexskills.policies.dexskills.configuration_dexskills import DexSkillsConfig
from lerobot_dexskills.policies.dexskills.modeling_dexskills import DexSkillsPolicy
from lerobot_dexskills.policies.dexskills.processor_dexskills import make_dexskills_pre_post_processors
from lerobot_dexskills.skills import skill

TINY = {"encoder_dims": (32, 32), "latent_dim": 16, "label_decoder_dims": (16,), "skill_bank_hidden_dims": (16,)}


def tiny_config(**kw) -> DexSkillsConfig:
    cfg = DexSkillsConfig(device="cpu", **{**TINY, **kw})
    cfg.input_features = {"observation.state": PolicyFeature(FeatureType.STATE, (27,)),
                          "observation.haptic_features": PolicyFeature(FeatureType.STATE, (83,))}
    cfg.output_features = {"action": PolicyFeature(FeatureType.ACTION, (9,))}
    return cfg


def train_batch(n: int = 8, tasks=("reach",) * 8) -> dict:
    return {
        "observation.state": torch.randn(n, 4, 27), "observation.haptic_features": torch.randn(n, 4, 83),
        "observation.state_is_pad": torch.zeros(n, 4, dtype=torch.bool), "action": torch.randn(n, 9), "task": list(tasks),
        "timestamp": torch.rand(n) * 3,
    }


def frame(n: int = 2) -> dict:
    return {"observation.state": torch.randn(n, 27), "observation.haptic_features": torch.randn(n, 83)}


def test_config_derives_window_indices_and_validates():
    cfg = DexSkillsConfig()
    assert cfg.input_indices == [-4, -2, 0] and cfg.target_indices == [-2, 0, 2]
    assert cfg.observation_delta_indices == [-4, -2, 0, 2] and cfg.smoothing_window == 30
    assert DexSkillsConfig(fps=10).observation_delta_indices == [-2, -1, 0, 1]
    for bad, match in [({"variant": "magic"}, "variant must be one of"), ({"mode": "dream"}, "mode must be"),
                       ({"plan": "reach,fly"}, "unknown skill name"), ({"window_offsets_s": (-0.125, 0.0)}, "whole number of frames"),
                       ({"variant": "pretrained_ae", "pretrain_steps": 3000}, "its label decoder never trains"),
                       ({"segmenter_update_every": 0}, "segmenter_update_every must be >= 1"),
                       ({"decoder_lag_frames": -1}, "decoder_lag_frames must be"), ({"decoder_lag_frames": 1.5}, "decoder_lag_frames must be")]:
        with pytest.raises(ValueError, match=match):
            DexSkillsConfig(**bad)


@pytest.mark.parametrize("decoder", ["paper", "semi_markov"])
def test_offline_decoding_reads_the_posterior_lag_frames_later(decoder):
    """With `decoder_lag_frames` k, frame t's skill comes from the posterior at t + k: a change
    the posterior shows at frame 30 is decoded at frame 30 - k, and the last k frames repeat the
    final posterior."""
    from dataclasses import replace

    import numpy as np

    from lerobot_dexskills.segmentation import offline_labels

    policy = DexSkillsPolicy(tiny_config(offline_decoder=decoder, smoothing_window_s=0.1))
    probs = np.full((60, 20), 0.01)
    probs[:30, 3], probs[30:, 7] = 0.81, 0.81
    at_zero = offline_labels(policy, probs)[0]
    assert np.flatnonzero(np.diff(at_zero)).tolist() == [29]
    policy.config = replace(policy.config, decoder_lag_frames=3)
    lagged, confidence = offline_labels(policy, probs)
    assert np.flatnonzero(np.diff(lagged)).tolist() == [26] and lagged[0] == 3 and lagged[-1] == 7
    shifted = probs[np.minimum(np.arange(60) + 3, 59)]
    policy.config = replace(policy.config, decoder_lag_frames=0)
    assert (offline_labels(policy, shifted)[0] == lagged).all()
    assert np.allclose(offline_labels(policy, shifted)[1], confidence)


def test_fps_is_checked_against_the_dataset():
    class Meta:
        fps = 30
        episodes = None

    with pytest.raises(ValueError, match="30 fps"):
        DexSkillsPolicy(tiny_config(), dataset_meta=Meta())


@pytest.mark.parametrize("variant", ["dexskills", "pretrained_ae", "feature_recovery", "feature_encoder", "raw_haptic", "calculated_features"])
def test_every_variant_trains_and_logs_its_parts(variant):
    torch.manual_seed(0)
    policy = DexSkillsPolicy(tiny_config(variant=variant, pretrain_steps=2, segmenter_update_every=1, dropout=0.0, input_noise_std=0.0, offset_noise_std=0.0, scale_noise_std=0.0))
    opt = torch.optim.Adam(policy.parameters(), lr=1e-2)
    batch = train_batch(tasks=["reach", "grasp"] * 4)
    losses = []
    for _ in range(6):
        loss, stats = policy(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    assert {"segmenter_loss", "classification_loss", "skill_bank_loss"} <= set(stats)
    assert ("reconstruction_loss" in stats) == (variant not in ("feature_encoder", "pretrained_ae"))  # stage 2 by now
    first = 2 if variant == "pretrained_ae" else 0  # its loss changes from MSE to CE at step 2
    assert int(policy.train_step) == 6 and losses[-1] < losses[first]


def test_pretrained_ae_stages_train_disjoint_parts():
    policy = DexSkillsPolicy(tiny_config(variant="pretrained_ae", pretrain_steps=1, segmenter_update_every=1))
    batch = train_batch()
    loss, stats = policy(batch)  # stage 1: autoencoder only
    loss.backward()
    assert "reconstruction_loss" in stats
    assert all(p.grad is None for p in policy.segmenter.label_decoder_parameters())
    policy.zero_grad(set_to_none=True)
    loss, _ = policy(batch)  # stage 2: label decoder on the frozen encoder
    loss.backward()
    assert all(p.grad is None for p in policy.segmenter.autoencoder_parameters())
    assert any(p.grad is not None for p in policy.segmenter.label_decoder_parameters())


def test_pretrained_ae_stages_each_get_their_own_schedule_and_it_survives_a_train_config():
    import draccus
    from lerobot.configs.train import TrainPipelineConfig

    cfg = DexSkillsConfig(device="cpu", variant="pretrained_ae", pretrain_steps=100, scheduler_decay_steps=300, scheduler_warmup_steps=10)
    schedule = cfg.get_scheduler_preset()
    opt = torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=cfg.optimizer_lr)
    scheduler, lrs = schedule.build(opt, 300), []
    for _ in range(300):
        lrs.append(opt.param_groups[0]["lr"] / cfg.optimizer_lr)
        opt.step()
        scheduler.step()
    assert lrs[99] < 0.01 and lrs[100] < 0.1 and lrs[110] > 0.99  # decayed, then warmed up again for the label decoder
    alone = DexSkillsConfig(device="cpu", scheduler_decay_steps=200, scheduler_warmup_steps=10).get_scheduler_preset()
    assert alone.type == "cosine_decay_with_warmup"
    lr_alone = alone.build(torch.optim.AdamW([torch.nn.Parameter(torch.zeros(1))], lr=cfg.optimizer_lr), 200).lr_lambdas[0]
    assert lrs[100:] == pytest.approx([lr_alone(step) for step in range(200)])  # stage 2 is a run of its own
    # what `--resume` reads back from train_config.json
    encoded = draccus.encode(TrainPipelineConfig(dataset=None, policy=cfg, scheduler=schedule))["scheduler"]
    assert encoded["type"] == "dexskills_two_stage"
    assert draccus.decode(TrainPipelineConfig.__dataclass_fields__["scheduler"].type, encoded) == schedule


def test_the_segmenter_learns_from_one_batch_in_k_the_bank_from_every_one():
    policy = DexSkillsPolicy(tiny_config(segmenter_update_every=3))
    batch = train_batch(tasks=["reach", "grasp"] * 4)
    for step in range(6):
        policy.zero_grad(set_to_none=True)
        loss, stats = policy(batch)
        loss.backward()
        segmenter_grads = [p.grad is not None for p in policy.segmenter.parameters()]
        assert all(segmenter_grads) if step % 3 == 0 else not any(segmenter_grads), step
        assert ("segmenter_loss" in stats) == (step % 3 == 0)
        assert all(p.grad is not None for s in ("reach", "grasp") for p in policy.skill_bank.mlps[skill(s).index].parameters())
    policy.eval()  # evaluation losses always include the segmenter's
    assert "segmenter_loss" in policy(batch)[1]


def test_training_needs_skill_labels():
    policy = DexSkillsPolicy(tiny_config())
    with pytest.raises(ValueError, match="each frame's task must be a skill name"):
        policy(train_batch(tasks=["LH_1: task A (sponge): reach,flip"] * 8))
    batch = train_batch()
    del batch["task"]
    with pytest.raises(ValueError, match="need each frame's `task`"):
        policy(batch)


@pytest.mark.parametrize("label_padded", [True, False])
def test_padded_windows_are_labelled_but_not_reconstructed(label_padded):
    policy = DexSkillsPolicy(tiny_config(dropout=0.0, input_noise_std=0.0, offset_noise_std=0.0, scale_noise_std=0.0,
                                         label_padded_windows=label_padded)).eval()
    batch = train_batch()
    batch["observation.state_is_pad"][0, 0] = True  # row 0's t-4 frame lies before its episode's start
    _, padded = policy(batch)
    batch["observation.state"][0, 0] += 5
    _, moved = policy(batch)
    assert moved["reconstruction_loss"] == padded["reconstruction_loss"]  # row 0 is left out of it
    assert (moved["classification_loss"] != padded["classification_loss"]) == label_padded
    batch["observation.state_is_pad"][0, 0] = False
    batch["observation.state_is_pad"][1, -1] = True  # row 1's t+2 target frame lies past its episode's end
    _, end = policy(batch)
    batch["observation.state"][1, -1] += 5
    _, end_moved = policy(batch)
    assert end_moved["reconstruction_loss"] == end["reconstruction_loss"]  # its target is not reconstructed
    batch["observation.state"][1, 0] += 5
    _, input_moved = policy(batch)
    assert input_moved["classification_loss"] != end_moved["classification_loss"]  # its real input is labelled


def test_plan_mode_follows_the_sequence_with_operator_and_auto_transitions():
    policy = DexSkillsPolicy(tiny_config(plan="reach,grasp,lift_with_grasp", transition="operator")).eval()
    obs = frame(3)
    action = policy.select_action(obs)
    assert action.shape == (3, 9)
    assert [c.name for c in policy.current_skill] == ["reach"] * 3
    policy.next_skill(rows=[1])
    policy.select_action(obs)
    assert [c.name for c in policy.current_skill] == ["reach", "grasp", "reach"]
    policy.reset()
    policy.select_action(obs)
    assert [c.name for c in policy.current_skill] == ["reach"] * 3

    auto = DexSkillsPolicy(tiny_config(plan="reach,grasp", transition="auto", max_skill_fraction=1.0)).eval()
    auto.skill_longest_s[skill("reach").index] = 0.5  # 10 frames at 20 fps: left after 10 frames at the latest
    names = []
    for _ in range(15):
        auto.select_action(frame(1))
        names.append(auto.current_skill[0].name)
    assert names[:9] == ["reach"] * 9 and names[-1] == "grasp"


@pytest.mark.parametrize(("frames", "ends_after"), [(1, 1), (2, 4), (3, None)])
def test_auto_transition_waits_for_termination_frames_in_a_row(frames, ends_after):
    policy = DexSkillsPolicy(tiny_config(plan="reach,grasp", transition="auto", switch_confidence=None,
                                         termination_frames=frames)).eval()
    reach = skill("reach").index
    policy.skill_episodes[reach], policy.skill_shortest_s[reach], policy.skill_longest_s[reach] = 1, 0.0, 10.0
    said = iter([1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0])  # the head's time left (s) at frames 0..7
    policy._predicted_time_left = lambda obs, skills: torch.full((len(obs),), next(said))
    names = []
    for _ in range(8):
        policy.select_action(frame(1))
        names.append(policy.current_skill[0].name)
    # a skill left after frame t's action executes the next one from frame t + 1
    assert names == (["reach"] * (ends_after + 1) + ["grasp"] * (7 - ends_after) if ends_after is not None else ["reach"] * 8)


class TwoEpisodes:
    """Dataset metadata of two primitive demonstrations: reach (40 frames), grasp (10 frames)."""

    fps = 20
    episodes = {"episode_index": [0, 1], "tasks": [["reach"], ["grasp"]], "length": [40, 10]}
    features = {HAPTIC_KEY: {VERSION_KEY: FEATURE_LAYOUT_VERSION}}
    root = "two_episodes"


def test_termination_heads_learn_the_time_left_to_each_demonstrations_end():
    torch.manual_seed(0)
    policy = DexSkillsPolicy(tiny_config(dropout=0.0, termination_hidden_dims=(32,)), dataset_meta=TwoEpisodes())
    frames = [(0, f) for f in range(40)] + [(1, f) for f in range(10)]
    batch = train_batch(len(frames), tasks=["reach"] * 40 + ["grasp"] * 10)
    batch["episode_index"] = torch.tensor([e for e, _ in frames])
    batch["timestamp"] = torch.tensor([f / 20 for _, f in frames])
    target = policy._time_left(batch)  # to the last frame, whose action meets the goal; capped at 2 s
    expected = [min(2.0, (39 - f) / 20) for f in range(40)] + [(9 - f) / 20 for f in range(10)]
    torch.testing.assert_close(target, torch.tensor(expected))
    opt = torch.optim.Adam(policy.termination.parameters(), lr=1e-2)
    for _ in range(300):
        loss, stats = policy(batch)
        opt.zero_grad()
        loss.backward()
        opt.step()
    assert stats["termination_loss"] < 1e-3
    bank_obs = policy._bank_obs(batch, policy._phase(torch.round(batch["timestamp"] * 20), policy._labels(batch)))
    left = policy._predicted_time_left(bank_obs, policy._labels(batch))
    assert (left < policy.config.termination_left_s).nonzero()[:, 0].tolist() == [39, 49]  # each episode's last frame
    del batch["episode_index"]
    with pytest.raises(ValueError, match="needs each frame's `episode_index`"):
        policy(batch)


@pytest.mark.parametrize("balance", [0.0, 0.5, 1.0])
def test_class_balance_weighs_each_skills_frames_by_its_share(balance):
    policy = DexSkillsPolicy(tiny_config(class_balance=balance, dropout=0.0), dataset_meta=TwoEpisodes())
    w = policy.class_weight
    reach, grasp = skill("reach").index, skill("grasp").index
    share = torch.tensor([0.8, 0.2])  # 40 and 10 of the 50 frames
    expected = share ** -balance / (share * share ** -balance).sum()
    torch.testing.assert_close(w[[reach, grasp]], expected)
    torch.testing.assert_close((w[[reach, grasp]] * share).sum(), torch.tensor(1.0))  # mean 1 over the frames
    if balance == 1.0:  # each skill weighs as much in total
        torch.testing.assert_close(w[reach] * 40, w[grasp] * 10)
    others = torch.ones(len(w), dtype=torch.bool)
    others[[reach, grasp]] = False
    assert (w[others] == (1.0 if balance == 0 else 0.0)).all()  # skills without frames carry no weight
    # The label loss is the cross-entropy with these weights (unweighted at 0).
    torch.manual_seed(0)
    batch = train_batch(tasks=["reach"] * 6 + ["grasp"] * 2)
    batch["episode_index"] = torch.tensor([0] * 6 + [1] * 2)
    policy.eval()
    x, _, _ = policy._windows(batch)
    logits = policy.segmenter(x).logits
    labels = policy._labels(batch)
    expected_ce = torch.nn.functional.cross_entropy(logits, labels, weight=w if balance else None, label_smoothing=0.1)
    stats = policy(batch)[1]
    assert stats["classification_loss"] == pytest.approx(expected_ce.item(), rel=1e-5)


@pytest.mark.parametrize("head", ["goal reached", "not reached", "untrained"])
def test_auto_transition_follows_the_termination_head(head):
    meta = None if head == "untrained" else TwoEpisodes()
    policy = DexSkillsPolicy(tiny_config(plan="reach,grasp", switch_confidence=None), dataset_meta=meta).eval()
    policy.skill_shortest_s[skill("reach").index] = 0.625  # shortest 12.5 frames: an early end after 0.8 x 12.5 = 10
    policy.skill_longest_s[skill("reach").index] = 1.0  # longest 20 frames: left after 1.5 x 20 = 30 at the latest
    with torch.no_grad():  # the reach head's output is its bias: no time left at every frame, or 10 s
        last = policy.termination.mlps[skill("reach").index][-1]
        last.weight.zero_()
        last.bias.fill_(0.0 if head != "not reached" else 10.0)
    names = []
    for _ in range(35):
        policy.select_action(frame(1))
        names.append(policy.current_skill[0].name)
    # decided after frame 11 (the head said "reached" at frames 10 and 11: termination_frames=2) / 30
    assert names.index("grasp") == (12 if head == "goal reached" else 31)


def test_plan_from_the_task_string_and_recognise_mode():
    policy = DexSkillsPolicy(tiny_config(transition="operator")).eval()
    obs = frame(2) | {"task": ["reach,flip", "pour"]}
    policy.select_action(obs)
    assert [c.name for c in policy.current_skill] == ["reach", "pour"]
    with pytest.raises(ValueError, match="plan mode needs a skill sequence"):
        DexSkillsPolicy(tiny_config()).eval().select_action(frame(1))

    rec = DexSkillsPolicy(tiny_config(mode="recognise")).eval()
    for _ in range(5):
        rec.select_action(frame(2))
    assert len(rec.current_skill) == 2 and all(0 <= c.confidence <= 1 for c in rec.current_skill)
    assert rec._acting.history.shape[1] == 5  # t-4 ... t kept per row


def test_recognise_mode_acts_with_the_skill_it_recognises():
    policy = DexSkillsPolicy(tiny_config(mode="recognise")).eval()
    obs = frame(2)
    with torch.no_grad():  # logits = the bias: the recognised skill is set exactly
        policy.segmenter.label_head.weight.zero_()
        policy.segmenter.label_head.bias.copy_(torch.full((20,), -10.0))
        policy.segmenter.label_head.bias[skill("pour").index] = 10.0
    action = policy.select_action(obs)
    assert [c.name for c in policy.current_skill] == ["pour", "pour"] and min(c.confidence for c in policy.current_skill) > 0.9
    torch.testing.assert_close(action, policy.skill_bank.mlps[skill("pour").index](policy._bank_obs(obs, torch.zeros(2))))
    for _ in range(2):  # 3 frames of pour in the smoothing window
        policy.select_action(obs)
    with torch.no_grad():
        policy.segmenter.label_head.bias.copy_(torch.full((20,), -10.0))
        policy.segmenter.label_head.bias[skill("flip").index] = 10.0
    names = []
    for _ in range(policy.config.smoothing_window):  # the smoothed recognition moves over within the window
        action = policy.select_action(obs)
        names.append(policy.current_skill[0].name)
    assert names[0] == "pour" and names[-1] == "flip"
    frames_in_flip = torch.full((2,), float(len(names) - 1 - names.index("flip")))
    phase = frames_in_flip / policy.config.fps / policy.skill_duration_s[skill("flip").index]
    torch.testing.assert_close(action, policy.skill_bank.mlps[skill("flip").index](policy._bank_obs(obs, phase)))


def test_bank_phase_counts_frames_in_the_current_skill():
    """The bank's last input is the time in the current skill over its median duration: 0 at the
    skill's first frame (as a primitive episode's first frame in training), reset by a transition."""
    policy = DexSkillsPolicy(tiny_config(plan="reach,grasp", transition="operator")).eval()
    seen = []
    for t in range(4):
        if t == 3:
            policy.next_skill([1])
        policy.select_action(frame(2))
        seen.append(policy.bank_inputs[:, -1].clone())  # what the bank saw
    reach, grasp = (float(policy.skill_duration_s[skill(n).index]) * policy.config.fps for n in ("reach", "grasp"))
    torch.testing.assert_close(torch.stack(seen), torch.tensor([[0, 0], [1 / reach] * 2, [2 / reach] * 2, [3 / reach, 0]]))


def test_predict_action_chunk_is_one_acting_step():
    import copy

    a = DexSkillsPolicy(tiny_config(plan="reach,grasp", transition="operator")).eval()
    b = copy.deepcopy(a)
    for t in range(4):
        obs = frame(2)
        if t == 2:
            a.next_skill([0])
            b.next_skill([0])
        torch.testing.assert_close(a.predict_action_chunk(obs)[:, 0], b.select_action(obs))
        assert a._acting.plan_pos.tolist() == b._acting.plan_pos.tolist() and a._acting.steps_in_skill.tolist() == b._acting.steps_in_skill.tolist()
        torch.testing.assert_close(a._acting.history, b._acting.history)


def test_bad_observations_are_refused_or_held_safely():
    policy = DexSkillsPolicy(tiny_config(plan="reach")).eval()
    with pytest.raises(ValueError, match="missing 'observation.haptic_features'"):
        policy.select_action({"observation.state": torch.randn(1, 27)})
    with pytest.raises(ValueError, match=r"observation.state must be \[B, 27\]"):
        policy.select_action({"observation.state": torch.randn(1, 26), "observation.haptic_features": torch.randn(1, 83)})
    good = frame(2)
    first = policy.select_action(good)
    bad = {k: v.clone() for k, v in good.items()}
    bad["observation.state"][1, 3] = float("nan")
    second = policy.select_action(bad)
    assert torch.isfinite(second).all()
    torch.testing.assert_close(second[1], first[1])  # row 1 holds its last safe action
    assert policy.faults == 1 and [c.faulted for c in policy.current_skill] == [False, True]
    third = policy.select_action(good)  # the episode goes on
    assert torch.isfinite(third).all() and not any(c.faulted for c in policy.current_skill)


def test_constant_dims_are_only_centred_on_every_load_path(tmp_path):
    """Fresh processors, a reload, and a reload with the stats replaced as `lerobot-train --policy.path`
    does (raw dataset stats into LeRobot's normaliser): a dim constant in training is only centred."""
    from lerobot.policies import make_pre_post_processors

    def stats():
        s = {k: {"mean": torch.full((d,), 2.0), "std": torch.full((d,), 0.5)} for k, d in
             (("observation.state", 27), ("observation.haptic_features", 83), ("action", 9))}
        s["observation.state"]["mean"][12], s["observation.state"]["std"][12] = 1.49, 4e-4  # float noise of a constant
        s["action"]["std"][3] = 0.0
        return s

    cfg = tiny_config()
    pre, post = make_dexskills_pre_post_processors(cfg, stats())
    pre.save_pretrained(tmp_path)
    post.save_pretrained(tmp_path)
    features = {**cfg.input_features, **cfg.output_features}
    fine_tune = {  # what lerobot_train.py passes with --policy.path (not --resume)
        "preprocessor_overrides": {"normalizer_processor": {"stats": stats(), "features": features, "norm_map": cfg.normalization_mapping}},
        "postprocessor_overrides": {"unnormalizer_processor": {"stats": stats(), "features": cfg.output_features,
                                                               "norm_map": cfg.normalization_mapping}},
    }
    paths = {"fresh": (pre, post), "reloaded": make_pre_post_processors(cfg, pretrained_path=str(tmp_path)),
             "fine-tune": make_pre_post_processors(cfg, pretrained_path=str(tmp_path), **fine_tune)}
    obs = {"observation.state": torch.full((3, 4, 27), 2.5), "observation.haptic_features": torch.full((3, 4, 83), 2.5)}
    obs["observation.state"][..., 12] = 1.49 + 0.03
    for name, (p, q) in paths.items():
        out = p(obs | {"action": torch.full((3, 9), 2.5)})
        assert out["observation.state"].shape == (3, 4, 27), name  # the probe rows are gone
        torch.testing.assert_close(out["observation.state"][..., 12], torch.full((3, 4), 0.03), atol=1e-4, rtol=0, msg=name)
        torch.testing.assert_close(out["observation.state"][..., 0], torch.full((3, 4), 1.0), msg=name)  # z-scored
        torch.testing.assert_close(out["action"][:, 3], torch.full((3,), 0.5), msg=name)  # std 0: centred
        action = q(torch.full((3, 9), 0.5))
        torch.testing.assert_close(action[:, 0], torch.full((3,), 2.25), msg=name)  # 0.5 * 0.5 + 2
        torch.testing.assert_close(action[:, 3], torch.full((3,), 2.0), msg=name)  # never moved in training: its mean


def test_online_classifier_matches_eager_and_follows_weight_updates():
    policy = DexSkillsPolicy(tiny_config(mode="recognise")).eval()
    x = torch.randn(3, policy.segmenter.input_dim)
    torch.testing.assert_close(policy._online_classifier(x), policy._classify(x)[0])
    with torch.no_grad():
        policy.segmenter.label_head.bias.add_(1.0)  # an in-place update, as an optimiser step makes
    torch.testing.assert_close(policy._online_classifier(x), policy._classify(x)[0])
    policy.load_state_dict(DexSkillsPolicy(tiny_config(mode="recognise")).state_dict())
    torch.testing.assert_close(policy._online_classifier(x), policy._classify(x)[0])
    assert policy.segmenter.training is False and not any("online" in k for k in policy.state_dict())
    with pytest.raises(RuntimeError, match="eval mode"):
        policy.train()._online_classifier(x)


def test_int8_acting_quantises_only_the_acting_classifier():
    """int8_acting: the acting classifier's logits are int8 ONNX Runtime's (close to, not equal
    to, float32's); the float32 graph comes back when the flag is off; offline `_classify` is
    never quantised."""
    torch.manual_seed(0)
    policy = DexSkillsPolicy(tiny_config(mode="recognise")).eval()
    x = torch.randn(32, policy.segmenter.input_dim)
    exact = policy._classify(x)[0]
    rows = [policy._online_classifier(x[i:i + 1], int8=True) for i in range(len(x))]  # batch 1, as when acting
    quantised = torch.cat(rows)
    assert not torch.equal(quantised, exact)
    assert (quantised - exact).abs().mean() < 0.25 * exact.abs().mean()  # a 32-wide untrained net: ~0.13
    torch.testing.assert_close(policy._online_classifier(x), exact)
    for flag in (False, True):  # the config's flag reaches the acting path (int8 by default)
        policy.config.int8_acting = flag
        policy.reset()
        policy.select_action(frame(1))
        assert policy._online_classifier._key[2] is flag


def test_prepare_acting_builds_every_graph_before_the_first_frame():
    policy = DexSkillsPolicy(tiny_config())
    policy.skill_episodes[5] = 0  # a skill without demonstrations never acts: no graph for it
    policy.prepare_acting()
    assert not policy.training and policy._online_classifier._session is not None
    built = [s for s in range(20) if policy.skill_bank._acting[s]._session is not None]
    assert built == [s for s in range(20) if s != 5]
    assert all(policy.termination._acting[s]._session is not None for s in built)
    key = policy._online_classifier._key
    policy.select_action({**frame(1), "task": "reach"})
    assert policy._online_classifier._key == key  # the first frame builds nothing


def test_skill_bank_acts_as_it_trains():
    """`SkillBank.act`: ONNX Runtime in eval mode equals the module (one skill per batch or mixed
    rows); in train mode it is the module itself, gradients and all."""
    policy = DexSkillsPolicy(tiny_config()).eval()
    obs, skills = torch.randn(5, policy.bank_in), np.array([3, 3, 0, 3, 7])
    for rows in (skills, np.full(5, 3)):
        torch.testing.assert_close(policy.skill_bank.act(obs, rows), policy.skill_bank(obs, rows))
    policy.train()
    policy.skill_bank.act(obs, skills).sum().backward()
    assert policy.skill_bank.mlps[7][0].weight.grad is not None


def test_pretrained_ae_trains_its_autoencoder_without_dropout():
    def rates(module):
        return {m.p for m in module.modules() if isinstance(m, torch.nn.Dropout)}

    pae = DexSkillsPolicy(tiny_config(variant="pretrained_ae", dropout=0.2)).segmenter
    assert rates(pae.encoder) == rates(pae.residual) == rates(pae.decoder) == set() and rates(pae.label_trunk) == {0.2}
    joint = DexSkillsPolicy(tiny_config(variant="dexskills", dropout=0.2)).segmenter
    assert rates(joint.encoder) == rates(joint.decoder) == rates(joint.label_trunk) == {0.2}
    with pytest.raises(ValueError, match="pretrain_dropout must be in"):
        tiny_config(variant="pretrained_ae", pretrain_dropout=1.0)


def test_session_shift_augmentation_is_shared_by_every_frame_of_input_and_target():
    policy = DexSkillsPolicy(tiny_config(offset_noise_std=0.3, scale_noise_std=0.1, input_noise_std=0.0))
    frame = torch.randn(64, policy.frame_dim)
    x = frame.repeat(1, len(policy.config.input_indices))
    shifted, target = policy._augment(x, x.clone())
    torch.testing.assert_close(shifted, target)
    frames = shifted.view(64, -1, policy.frame_dim)
    torch.testing.assert_close(frames[:, 0], frames[:, -1])  # one shift per window, not per frame
    gain = (frames[:, 0] - frames[:, 0].mean(0)).std() / (frame - frame.mean(0)).std()
    assert not torch.allclose(shifted, x) and 0.8 < gain < 1.3


def _state_of(policy) -> tuple:
    h = policy._acting.history
    return (None if h is None else (h.dtype, tuple(h.shape), h.copy())), list(map(list, policy._acting.plan)), policy._acting.plan_pos.copy()


@pytest.mark.parametrize("bad, expect", [
    (lambda f: {**f, "observation.state": f["observation.state"].bool()}, "must hold real numbers, got dtype torch.bool"),
    (lambda f: {**f, "observation.state": [["x"] * 27] * 2}, "must be a tensor or array of numbers"),
    (lambda f: {**f, "observation.state": torch.randn(3, 27)}, "different batch sizes"),
    (lambda f: {k: v[:0] for k, v in f.items()}, "batch size 0"),
    (lambda f: {**f, "task": ["reach"]}, "task must be a string or 2 strings"),
    (lambda f: {**f, "task": ["reach,juggle", "reach"]}, "juggle"),
], ids=["bool", "strings", "batch_mismatch", "empty", "short_task_list", "unknown_skill"])
def test_a_refused_call_leaves_the_policy_as_it_was(bad, expect):
    """Each bad call is one clear error, and the next good call works as if it never happened."""
    policy = DexSkillsPolicy(tiny_config()).eval()
    good = {**frame(2), "task": ["reach,grasp", "reach"]}
    policy.select_action(good)
    before = _state_of(policy)
    with pytest.raises(ValueError, match=expect):
        policy.select_action(bad(good))
    after = _state_of(policy)
    (h0, plans0, pos0), (h1, plans1, pos1) = before, after
    assert h0[:2] == h1[:2] and np.array_equal(h0[2], h1[2]) and plans0 == plans1 and (pos0 == pos1).all()
    assert policy.select_action(good).shape == (2, 9)


def test_conversions_clipping_and_non_finite_outputs():
    policy = DexSkillsPolicy(tiny_config(plan="reach")).eval()
    f = frame(1)
    as_numpy = {k: v.double().numpy() for k, v in f.items()}  # float64 numpy: what a user means is float32
    a = policy.select_action(as_numpy)
    assert a.dtype == torch.float32 and policy._acting.history.dtype == np.float32 and policy.faults == 0
    huge = {k: v.clone() for k, v in f.items()}
    huge["observation.state"][0, 0] = 3e38  # normalised input far outside training: clipped, a fault
    out = policy.select_action(huge)
    assert torch.isfinite(out).all() and policy.faults == 1 and policy.current_skill[0].faulted
    last = [m for m in policy.skill_bank.mlps[skill("reach").index].modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last.bias.fill_(float("inf"))  # an infinite action is held
    held = policy.select_action(f)
    torch.testing.assert_close(held, out)
    assert policy.faults == 2 and policy.current_skill[0].faulted
    with pytest.raises(ValueError, match="batch size changed from 1 to 2"):
        policy.select_action(frame(2))


def test_task_change_replans_the_row_and_next_skill_checks_rows():
    policy = DexSkillsPolicy(tiny_config(transition="operator")).eval()
    policy.select_action({**frame(2), "task": ["reach,grasp", "reach,grasp"]})
    policy.next_skill([1])
    policy.select_action({**frame(2), "task": ["reach,grasp", "reach,grasp"]})
    assert [c.name for c in policy.current_skill] == ["reach", "grasp"]
    policy.select_action({**frame(2), "task": ["reach,grasp", "pour"]})  # row 1 got a new instruction
    assert [c.name for c in policy.current_skill] == ["reach", "pour"]
    for rows in ([-1], [2], [True]):
        with pytest.raises(ValueError, match="not rows of the current batch"):
            policy.next_skill(rows)


def test_recognise_mode_has_no_confidence_on_nan_frames():
    policy = DexSkillsPolicy(tiny_config(mode="recognise")).eval()
    policy.select_action(frame(1))
    nan = {k: torch.full_like(v, float("nan")) for k, v in frame(1).items()}
    for _ in range(100):
        policy.select_action(nan)
    assert policy.faults == 100 and policy.current_skill[0].faulted and policy.current_skill[0].confidence == 0.0
