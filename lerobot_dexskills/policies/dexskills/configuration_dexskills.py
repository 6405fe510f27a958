"""Configuration of the `dexskills` policy: haptic skill segmenter + one MLP per skill."""

from __future__ import annotations

from dataclasses import dataclass, field

from lerobot.configs.policies import PreTrainedConfig
from lerobot.configs.types import NormalizationMode
from lerobot.optim.optimizers import AdamWConfig, OptimizerConfig
from lerobot.optim.schedulers import CosineDecayWithWarmupSchedulerConfig, LRSchedulerConfig
from torch.optim import Optimizer
from torch.optim.lr_scheduler import LambdaLR

from lerobot_dexskills.layout import FEATURE_DIM, FEATURE_LAYOUT_VERSION, FPS, STATE_DIM
from lerobot_dexskills.skills import parse_skill_sequence

HAPTIC_FEATURES = "observation.haptic_features"
STATE = "observation.state"
ENV_STATE = "observation.environment_state"
SKILLS_DONE = "observation.skills_done"  # the env's count of completed skills: an oracle, never an input

# Segmenter variants (the paper's Table III, "Comparative Performance Evaluation"):
# name -> (input/target keys, decoder target: "next" window, "same" window, or None = no decoder)
VARIANTS: dict[str, tuple[tuple[str, ...], str | None]] = {
    "dexskills": ((HAPTIC_FEATURES, STATE), "next"),  # auto-regressive AE + label decoder, trained jointly
    "pretrained_ae": ((HAPTIC_FEATURES, STATE), "next"),  # AE first (pretrain_steps), then the label decoder alone
    "feature_recovery": ((HAPTIC_FEATURES, STATE), "same"),  # AE reconstructs its input: no temporal prediction
    "feature_encoder": ((HAPTIC_FEATURES, STATE), None),  # encoder + label decoder, no decoder
    "raw_haptic": ((STATE,), "next"),  # raw haptic data only (state)
    "calculated_features": ((HAPTIC_FEATURES,), "next"),  # calculated features only
}


@PreTrainedConfig.register_subclass("dexskills")
@dataclass
class DexSkillsConfig(PreTrainedConfig):
    """DexSkills (Mao, Giudici et al.): segment haptic demonstrations into 20 primitive skills and
    execute a skill sequence with one behaviour-cloning MLP per skill.

    Inputs: `observation.haptic_features` (83) and `observation.state` (27) in the release's layout
    (the converter's datasets, or recordings of the `ur5_allegro` robot); optionally
    `observation.environment_state` (the object pose, which the paper's skill policies assume known).
    `observation.skills_done` (a simulator's count of completed skills) is an oracle, not an
    observation: it is dropped from the inputs (neither normalised nor learnt from) and read raw
    only by `transition="oracle"`.
    Output: `action`, whatever its width in the dataset (the release's 9-d teleoperation command,
    the robot's 18-d [ΔEE, ΔFingertip]). Labels come from each training frame's `task` string (a
    primitive frame's task is its skill's snake_case name).

    Inputs:
        feature_layout_version: how the policy's state / haptic features are computed
            (`layout.FEATURE_LAYOUT_VERSION`); a dataset of another version is refused when the
            policy is built from it or segments it.

    Temporal window:
        fps: dataset frame rate; checked against the dataset at construction.
        window_offsets_s: times of the segmenter's input frames relative to the current one
            (the paper's [t-0.2, t-0.1, t] s).
        prediction_offset_s: how far ahead the auto-regressive target window lies (0.1 s: the
            window [t-0.1, t, t+0.1]). The LeRobot `observation_delta_indices` are derived from both.

    Segmenter (see `segmenter.HapticSegmenter`):
        variant: one of VARIANTS (Table III); `dexskills` is the paper's method.
        encoder_dims, latent_dim, n_residual_blocks, label_decoder_dims: the authors' architecture
            (1024-512-512-512-512, latent 512, 2 residual blocks, label decoder 512-256-128-20).
        segmenter_norm: normalisation before every hidden activation of the segmenter (`layer`,
            `batch` or None); LayerNorm made training stable and generalised best across sessions.
        dropout: dropout after every hidden activation of the segmenter.
        offset_noise_std / scale_noise_std: std of a random offset and of a random relative gain
            per training window and dim (normalised units), the same for every frame of the input
            and target windows: they simulate the shift between recording sessions, the main error
            source on unseen recordings.
        input_noise_std: i.i.d. Gaussian noise added to the input window only in training.
        label_smoothing: cross-entropy label smoothing.
        class_balance: exponent of the inverse class-frequency weights of the label cross-entropy:
            a skill's frames weigh (its share of the training frames) ** -class_balance, scaled to a
            mean of 1 over the frames (0: unweighted, the paper; 1: every skill weighs as much in
            total). A skill demonstrated in a few short episodes (a 3-frame touch) is otherwise
            outweighed by its neighbours.
        label_padded_windows: train the label decoder on every frame, windows reaching before the
            episode's start included (edge-padded, as the first frames of every recording are when
            it is segmented); False: only windows of real frames. Frames whose target window
            reaches past the episode's end are always labelled (their input is real); only the
            reconstruction loss leaves them out. Without this a skill demonstrated in 6 frames
            (a pre-grasp from rest) has no labelled frame at all.
        reconstruction_weight / classification_weight: weights of MSE(target window) and CE(skill).
        pretrain_steps: for `pretrained_ae`, optimiser steps of AE-only training before the label
            decoder is trained alone on the frozen encoder (the step counter is saved in checkpoints).
            Must be below `scheduler_decay_steps` (the run's length in the recipe), else the label
            decoder would never train.
        pretrain_dropout: for `pretrained_ae`, dropout in the autoencoder (`dropout` still applies to
            the label decoder). 0: an autoencoder trained without labels under dropout keeps little
            skill information in its latent (README, "Segmentation results").
        excluded_feature_dims: haptic feature dims never fed to the segmenter (default: the
            triu(log cov) terms 71-82, which cannot be recomputed for new recordings).
        normalization_std_floor: observation dims whose normalisation scale (std) is below it are
            only centred (std taken as 1), so dims constant in the training data (state 12, features
            12-14) do not blow up on other data (`processor_dexskills.ScaleFloorStep`, on every load
            path; actions are only centred where their std is 0).

    Skill bank:
        skill_bank_keys: the observations each skill's MLP acts from (current frame). None: every one
            of `observation.state` (hand joints, touch, EE position: where the robot is),
            `observation.haptic_features` (EE orientation and velocity, fingertip poses: the frames
            the ΔEE / ΔFingertip action moves; the segmenter's excluded dims left out here too) and
            `observation.environment_state` (the object pose: where to reach, which the paper's skill
            policies assume known) that the dataset has. The release has no object pose, so its
            bank acts from the robot's own state; a simulated dataset adds the pose.
        skill_bank_env_state_dims: how many leading dims of `observation.environment_state` the bank
            reads (None: all). 7 in `dexskills_sim`'s layout: the object's pose now, not its pose at
            the episode's start (the other 7), which in a primitive demonstration is where the skill
            began but in a long-horizon episode is where the first skill began.
        skill_bank_phase: append the time the row has spent in its current skill, as a fraction of
            the skill's median demonstrated duration, to the bank's inputs (in training: the frame's
            time in its primitive episode, which is one skill). A skill that repeats a motion (shake:
            two strokes out and back) passes the same state on the way out and back, and only the
            time tells them apart.
        skill_bank_hidden_dims: hidden widths of each skill's MLP.
        termination_hidden_dims: hidden widths of each skill's termination head (the bank's inputs
            -> time left to the skill's goal; `modeling_dexskills` says how it is
            trained and why).
        segmenter_loss_weight / skill_bank_loss_weight / termination_loss_weight: weights of the parts
            in `forward`'s loss.
        segmenter_update_every: the segmenter learns from one training batch in this many; the skill
            bank and the termination heads learn from every batch. Each skill's MLP sees only its
            skill's rows of a batch and needs several times the segmenter's updates to fit (sim
            primitives, held-out action MSE of pre_grasp: 0.029 after 1142 updates, 0.008 after
            3426), while a batch without the segmenter costs a fraction of one with it. The
            schedules (`scheduler_*`, `pretrain_steps`) count every batch.

    Offline segmentation (`dexskills segment` / `evaluate` / `annotate`: a whole recording at once):
        offline_decoder: `paper`, the authors' frame-wise look-ahead smoothing over `smoothing_window_s`;
            or `semi_markov`, the most likely sequence of (skill, duration) segments
            (`evaluation.semi_markov`) with log-normal durations around each skill's median
            demonstrated duration and the Table I "pre -> skill" grammar.
        decoder_duration_log_std: spread of the semi-Markov duration prior (log space): operators
            in long demonstrations are not timed like the primitives.
        decoder_duration_weight: weight of the duration prior against the frames' log-probabilities.
        decoder_prior_weight: 1 divides the training class prior out of the frame posteriors
            (scaled likelihoods, as hybrid HMMs use); 0 keeps the posteriors.
        decoder_pre_bonus: how much more likely a "pre" skill is followed by its skill than by another.
        decoder_lag_frames: frame t's skill is decoded from the segmenter's posterior at t + lag (the
            last frames repeat the final posterior). The segmenter's windows end at their frame, so
            its evidence of a skill change comes after the change: a label names the skill whose
            action is sent at t, and the observation shows that action only at t + 1 (its velocity
            features, six samples back, later still). Offline the later frames are there. 0 is the
            online reading. `dexskills choose-decoder` picks it with the other settings.

    Smoothing and acting:
        smoothing_window_s: the paper's 1.5 s window of summed softmax probabilities.
        mode: `plan` follows `plan`, else the row's entry in `plans`, else the `task` string sent with
            observations, as a comma-separated list of snake_case skills; `recognise` segments online
            and acts with the recognised skill.
        plan: the skill sequence for `plan` mode, e.g. "reach,flip,pre_touch,touch".
        plans: path of a JSON file {task description: skill sequence}; in `plan` mode each row's
            `task` string (an env's task description) selects its plan. A task missing from the file
            is an error. Plans naming a skill the bank has no demonstrations of are refused at reset.
        transition: `auto` advances the plan by the rule documented in `modeling_dexskills`; `operator`
            advances only on `policy.next_skill()` (the paper's operator); `oracle` follows the env's
            `observation.skills_done` (the operator played by the simulator's skill-goal signal).
        min_skill_fraction / max_skill_fraction: the auto rule's bounds, as fractions of a skill's
            shortest demonstration (the earliest an early end may come) and of its longest (the
            latest it is left): a skill's starts can differ tenfold in duration (a pre-grasp that
            first turns the wrist), so the floor is the shortest start's, never the median's. 0.8
            was chosen on development seeds 250,000-250,004 of the closed loop, oracle plans: (b)
            0.642 against 0.589 for 0.5 x the median (the previous rule) and 0.579 for 0.5 x the
            shortest (the README, closed loop).
        termination_left_s: a skill ends early once its termination head predicts less than this
            time left to its goal (0.025 s: half a frame at 20 fps; None: the heads are not consulted).
        termination_frames: the head must say so on this many consecutive frames (1: the first such
            frame ends the skill).
            2, chosen on development seeds of the closed loop, oracle plans, method (b): a head
            that dips under the threshold for one frame mid-skill no longer ends it (seeds
            250,000-250,009: 0.805 at 1, 0.880 at 2, 0.765 at 3; 260,000-260,009: 0.795 at 1,
            0.825 at 2). Each end comes a frame later: a skill held on past its goal moves the
            state the next one begins in, which is why 3 is worse (README, closed loop).
        switch_confidence: smoothed segmenter probability of the next planned skill that ends a skill
            early (None: recognition is not consulted).
        input_clip: online inputs are clipped to +-input_clip in normalised units (training std): far
            outside what training saw the networks' outputs mean nothing (an input of 3e38 gave an
            infinite action); each clipped row counts as a fault.
        int8_acting: acting on a CPU runs the segmenter's classifier with int8 weights (ONNX Runtime's
            dynamic quantisation, per output channel; False: float32, the trained values): at batch
            1 about a third of float32's time, so `select_action` with its processors meets a p99 of
            1 ms on one core. Measured to hold: on the release's long-horizon recordings online
            recognition picks the same skill as float32 on 99.0% of frames (accuracy 0.465 against
            0.467); in the simulated closed loop all 200 episodes of (b) and (c) on development seeds
            250,000-250,004 went as with float32, transition for transition (README). The bank, the
            termination heads, training and offline segmentation (`segment`, `evaluate`,
            `annotate`) always run in float32.

    Optimiser: AdamW (`optimizer_lr`, `optimizer_weight_decay`, `optimizer_grad_clip_norm`; torch's
    fused kernel, `FusedAdamWConfig`), cosine
    decay with warm-up (`scheduler_warmup_steps`, `scheduler_decay_steps`, `scheduler_decay_lr`); the
    defaults are the recipe for 30 segmenter epochs of the release's primitives at batch 1024 (30 x
    `segmenter_update_every` passes of the data, about one segmenter epoch of warm-up), chosen on
    held-out development recordings only (README, "Segmentation results").
    """

    feature_layout_version: int = FEATURE_LAYOUT_VERSION
    fps: int = FPS
    window_offsets_s: tuple[float, ...] = (-0.2, -0.1, 0.0)
    prediction_offset_s: float = 0.1

    variant: str = "dexskills"
    encoder_dims: tuple[int, ...] = (1024, 512, 512, 512, 512)
    latent_dim: int = 512
    n_residual_blocks: int = 2
    label_decoder_dims: tuple[int, ...] = (256, 128)
    segmenter_norm: str | None = "layer"
    dropout: float = 0.2
    offset_noise_std: float = 0.3
    scale_noise_std: float = 0.1
    input_noise_std: float = 0.1
    label_smoothing: float = 0.1
    class_balance: float = 0.0
    label_padded_windows: bool = True
    reconstruction_weight: float = 1.0
    classification_weight: float = 1.0
    pretrain_steps: int = 1116  # half the default schedule
    pretrain_dropout: float = 0.0
    excluded_feature_dims: tuple[int, ...] = tuple(range(71, 83))
    normalization_std_floor: float = 1e-2

    skill_bank_keys: tuple[str, ...] | None = None
    skill_bank_env_state_dims: int | None = 7
    skill_bank_phase: bool = True
    skill_bank_hidden_dims: tuple[int, ...] = (256, 256)
    termination_hidden_dims: tuple[int, ...] = (128, 128)
    segmenter_loss_weight: float = 1.0
    skill_bank_loss_weight: float = 1.0
    termination_loss_weight: float = 1.0
    segmenter_update_every: int = 4

    offline_decoder: str = "paper"
    decoder_duration_log_std: float = 0.6
    decoder_duration_weight: float = 1.0
    decoder_prior_weight: float = 0.0
    decoder_pre_bonus: float = 5.0
    decoder_lag_frames: int = 0
    smoothing_window_s: float = 1.5
    mode: str = "plan"
    plan: str | None = None
    plans: str | None = None
    transition: str = "auto"
    min_skill_fraction: float = 0.8
    max_skill_fraction: float = 1.5
    termination_left_s: float | None = 0.025
    termination_frames: int = 2
    switch_confidence: float | None = 0.6
    input_clip: float = 10.0
    int8_acting: bool = True

    optimizer_lr: float = 2e-3
    optimizer_weight_decay: float = 1e-4
    optimizer_grad_clip_norm: float = 1.0
    scheduler_warmup_steps: int = 80
    scheduler_decay_steps: int = 2232
    scheduler_decay_lr: float = 1e-6

    normalization_mapping: dict[str, NormalizationMode] = field(
        default_factory=lambda: {
            "STATE": NormalizationMode.MEAN_STD,
            "ENV": NormalizationMode.MEAN_STD,
            "ACTION": NormalizationMode.MEAN_STD,
        }
    )

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.variant not in VARIANTS:
            raise ValueError(f"variant must be one of {list(VARIANTS)}, got {self.variant!r}")
        if self.mode not in ("plan", "recognise"):
            raise ValueError(f"mode must be 'plan' or 'recognise', got {self.mode!r}")
        if self.transition not in ("auto", "operator", "oracle"):
            raise ValueError(f"transition must be 'auto', 'operator' or 'oracle', got {self.transition!r}")
        if self.plan is not None:
            parse_skill_sequence(self.plan)  # raises on unknown names
        if self.fps <= 0:
            raise ValueError(f"fps must be positive, got {self.fps}")
        offsets = [*self.window_offsets_s, self.prediction_offset_s]
        for t in offsets:
            if abs(t * self.fps - round(t * self.fps)) > 1e-6:
                raise ValueError(f"offset {t} s is not a whole number of frames at {self.fps} fps")
        if list(self.window_offsets_s) != sorted(self.window_offsets_s) or self.window_offsets_s[-1] != 0.0:
            raise ValueError(f"window_offsets_s must be increasing and end at 0.0, got {self.window_offsets_s}")
        if self.prediction_offset_s <= 0:
            raise ValueError(f"prediction_offset_s must be positive, got {self.prediction_offset_s}")
        if not all(0 <= d < FEATURE_DIM for d in self.excluded_feature_dims):
            raise ValueError(f"excluded_feature_dims must lie in 0..{FEATURE_DIM - 1}, got {self.excluded_feature_dims}")
        if self.segmenter_norm not in (None, "layer", "batch"):
            raise ValueError(f"segmenter_norm must be 'layer', 'batch' or None, got {self.segmenter_norm!r}")
        for name in ("offset_noise_std", "scale_noise_std", "input_noise_std", "class_balance"):
            if getattr(self, name) < 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.variant == "pretrained_ae" and not 0 <= self.pretrain_steps < self.scheduler_decay_steps:
            raise ValueError(
                f"pretrained_ae: pretrain_steps ({self.pretrain_steps}) must be in [0, scheduler_decay_steps = "
                f"{self.scheduler_decay_steps}), else its label decoder never trains; set both for the run's --steps"
            )
        if self.segmenter_update_every < 1:
            raise ValueError(f"segmenter_update_every must be >= 1, got {self.segmenter_update_every}")
        if not (0.0 <= self.dropout < 1.0 and 0.0 <= self.pretrain_dropout < 1.0):
            raise ValueError(f"dropout and pretrain_dropout must be in [0, 1), got {self.dropout}, {self.pretrain_dropout}")
        if self.normalization_std_floor <= 0:
            raise ValueError("normalization_std_floor must be positive")
        if not 0 < self.min_skill_fraction <= self.max_skill_fraction:
            raise ValueError("need 0 < min_skill_fraction <= max_skill_fraction")
        if self.switch_confidence is not None and not 0 < self.switch_confidence <= 1:
            raise ValueError(f"switch_confidence must be a probability in (0, 1] or None (not consulted), got {self.switch_confidence}")
        if self.termination_frames < 1:
            raise ValueError(f"termination_frames must be >= 1 (consecutive frames), got {self.termination_frames}")
        if self.termination_left_s is not None and not self.termination_left_s > 0:
            raise ValueError(f"termination_left_s must be positive (s) or None (not consulted), got {self.termination_left_s}")
        if self.smoothing_window_s <= 0:
            raise ValueError("smoothing_window_s must be positive")
        if self.offline_decoder not in ("paper", "semi_markov"):
            raise ValueError(f"offline_decoder must be 'paper' or 'semi_markov', got {self.offline_decoder!r}")
        for name in ("decoder_duration_log_std", "decoder_pre_bonus"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if isinstance(self.decoder_lag_frames, bool) or not isinstance(self.decoder_lag_frames, int) or self.decoder_lag_frames < 0:
            raise ValueError(f"decoder_lag_frames must be a whole number of frames >= 0, got {self.decoder_lag_frames!r}")
        for name in ("decoder_duration_weight", "decoder_prior_weight"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        if self.skill_bank_env_state_dims is not None and self.skill_bank_env_state_dims < 1:
            raise ValueError(f"skill_bank_env_state_dims must be >= 1 or None (all), got {self.skill_bank_env_state_dims}")
        if not self.input_clip > 0:
            raise ValueError(f"input_clip must be positive (training std), got {self.input_clip}")

    # -- temporal indices -------------------------------------------------------------------
    @property
    def input_indices(self) -> list[int]:
        """Frame offsets of the segmenter's input window ([-4, -2, 0] at 20 fps)."""
        return [round(t * self.fps) for t in self.window_offsets_s]

    @property
    def target_indices(self) -> list[int]:
        """Frame offsets of the auto-regressive target window ([-2, 0, 2])."""
        return [i + round(self.prediction_offset_s * self.fps) for i in self.input_indices]

    @property
    def observation_delta_indices(self) -> list[int]:
        return sorted(set(self.input_indices) | set(self.target_indices))

    @property
    def action_delta_indices(self) -> None:
        return None

    @property
    def reward_delta_indices(self) -> None:
        return None

    @property
    def smoothing_window(self) -> int:
        """The smoothing window in frames (30 at 20 fps)."""
        return max(1, round(self.smoothing_window_s * self.fps))

    @property
    def segmenter_keys(self) -> tuple[str, ...]:
        return VARIANTS[self.variant][0]

    @property
    def decoder_target(self) -> str | None:
        return VARIANTS[self.variant][1]

    @property
    def bank_keys(self) -> tuple[str, ...]:
        """The skill bank's inputs: `skill_bank_keys`, else those of (state, haptic features,
        environment state) that the input features hold."""
        if self.skill_bank_keys is not None:
            return tuple(self.skill_bank_keys)
        return tuple(k for k in (STATE, HAPTIC_FEATURES, ENV_STATE) if k in self.input_features)

    @property
    def acting_keys(self) -> tuple[str, ...]:
        """The observations `select_action` needs: the segmenter's and the bank's (a dataset
        feature neither reads, e.g. the object pose of a bank trained without it, is not needed)."""
        return tuple(k for k in self.input_features if k in (*self.segmenter_keys, *self.bank_keys))

    def get_optimizer_preset(self) -> AdamWConfig:
        return FusedAdamWConfig(lr=self.optimizer_lr, weight_decay=self.optimizer_weight_decay, grad_clip_norm=self.optimizer_grad_clip_norm)

    def get_scheduler_preset(self) -> LRSchedulerConfig:
        schedule = CosineDecayWithWarmupSchedulerConfig(
            peak_lr=self.optimizer_lr,
            decay_lr=self.scheduler_decay_lr,
            num_warmup_steps=self.scheduler_warmup_steps,
            num_decay_steps=self.scheduler_decay_steps,
        )
        if self.variant == "pretrained_ae":
            return TwoStageCosineSchedulerConfig(**vars(schedule), stage_steps=self.pretrain_steps)
        return schedule

    def validate_features(self) -> None:
        self.input_features.pop(SKILLS_DONE, None)  # an oracle signal (see the class docstring)
        expected = {HAPTIC_FEATURES: FEATURE_DIM, STATE: STATE_DIM}
        for key in self.segmenter_keys:
            ft = self.input_features.get(key)
            if ft is None:
                raise ValueError(f"the dexskills policy needs input feature {key!r}; got {sorted(self.input_features)}")
            if tuple(ft.shape) != (expected[key],):
                raise ValueError(f"{key} must have shape ({expected[key]},) (the release's layout), got {tuple(ft.shape)}")
        if "action" not in self.output_features:
            raise ValueError("the dexskills policy needs an 'action' output feature")
        missing = [k for k in self.bank_keys if k not in self.input_features]
        if missing or not self.bank_keys:
            raise ValueError(f"skill_bank_keys {list(self.bank_keys)}: not among the input features {sorted(self.input_features)}")
        env = self.input_features.get(ENV_STATE)
        if ENV_STATE in self.bank_keys and self.skill_bank_env_state_dims is not None and env.shape[0] < self.skill_bank_env_state_dims:
            raise ValueError(f"skill_bank_env_state_dims={self.skill_bank_env_state_dims} but {ENV_STATE} has {env.shape[0]} dims; "
                             "set it to at most that, or None (all)")


@OptimizerConfig.register_subclass("dexskills_adamw")
@dataclass
class FusedAdamWConfig(AdamWConfig):
    """LeRobot's AdamW with torch's fused kernel (`fused=True`, CPU and CUDA): the policy has ~300
    small parameter tensors (20 skill MLPs, 20 termination heads, the segmenter), which the
    default per-tensor loop updates one op at a time: 28-42 ms a skill-bank step on this CPU
    against 7 ms fused (`benchmarks/bench_training_step.py`). The same update rule."""

    fused: bool = True


@LRSchedulerConfig.register_subclass("dexskills_two_stage")
@dataclass
class TwoStageCosineSchedulerConfig(CosineDecayWithWarmupSchedulerConfig):
    """`pretrained_ae`'s schedule: LeRobot's cosine decay with warm-up over the autoencoder's
    `stage_steps`, then again from the peak over the rest of `num_decay_steps` for the label
    decoder, as if each stage were its own run (one cosine over both would leave the label decoder
    only the decayed tail). A run shorter than `num_decay_steps` shortens the second stage."""

    stage_steps: int = 0

    def build(self, optimizer: Optimizer, num_training_steps: int) -> LambdaLR:
        def stage(decay_steps: int, run_steps: int):
            cosine = CosineDecayWithWarmupSchedulerConfig(self.num_warmup_steps, max(decay_steps, 1), self.peak_lr, self.decay_lr)
            return cosine.build(optimizer, max(run_steps, 1)).lr_lambdas[0]

        first = stage(self.stage_steps, self.stage_steps)
        second = stage(self.num_decay_steps - self.stage_steps, num_training_steps - self.stage_steps)
        return LambdaLR(optimizer, lambda step: first(step) if step < self.stage_steps else second(step - self.stage_steps))
