"""`DexSkillsSimEnv`: the gymnasium env `lerobot-eval --env.type=dexskills_sim` runs.

A thin task layer over the `ur5_allegro` robot with its MuJoCo backend, so the env and
recordings from the robot share one action path (safety, IK) and one observation path:

- `agent_pos` (27) and `haptic_features` (83): the release's `observation.state` and
  `observation.haptic_features`, built by `lerobot_dexskills.features` from the robot's
  observation through `ur5_allegro.raw_frame`, as recordings from the robot are (LeRobot's
  `preprocess_observation` maps them to those keys);
- `environment_state` (14): the task object's position and (x, y, z, w) quaternion (the
  release's quaternion order), the object location the paper's skill policies assume known,
  then the same pose at the episode's start: what success is measured against (lift height,
  transport distance, displacement, rotation), so a policy sees how far the goal is;
- `skills_done` (1): how many of the task's skills have their goal met, in order (0 or 1
  for a primitive task): the oracle transition signal, not a robot observation.

The action is the robot's 18-d `[ΔEE, ΔFingertip]` in `ACTION_KEYS` order. Every
`reset()` and `step()` reports `info["is_success"]`, and the episode terminates on success.

`reset(options={"action_noise": f})` perturbs the experts a recording learns from (DART,
Laskey et al. 2017): the experts that prepare the start run with Gaussian noise on the flange
(std f x its per-step caps; fingertips unperturbed, a grasp must hold), so the start is
spread as an imperfect previous skill spreads it, and `perturbed()` gives the recorder the
same noise for the episode's own steps.
"""

from __future__ import annotations

import os
from collections import OrderedDict, deque
from collections.abc import Callable

import gymnasium as gym
import mujoco
import numpy as np
from scipy.spatial.transform import Rotation

from lerobot_dexskills.envs.prep_cache import PREP_CACHE, PrepCache
from lerobot_dexskills.envs.scripted import ScriptedController
from lerobot_dexskills.envs.sim_skill import ChainExpert
from lerobot_dexskills.envs.tasks import Task, make_task
from lerobot_dexskills.features import LAG, HapticFeatureExtractor
from lerobot_dexskills.layout import FEATURE_DIM, STATE_DIM
from lerobot_dexskills.robots.ur5_allegro import ACTION_KEYS, UR5Allegro, UR5AllegroConfig, raw_frame
from lerobot_dexskills.sim.robot_description import EE_LINK
from lerobot_dexskills.sim.scene import BOTTLE, N_SPHERES, OBJECTS, PACKAGE, PACKAGE_WALL, SPHERE_RADIUS

ENV_STATE_DIM = 14  # object pose now (7), object pose at the episode's start (7)
NOISE_STREAM = 0xDA27  # the action noise's seed is (reset seed, this): placements are the noise-free episode's
TURN_STEPS = 20  # `move_hand(turned_from=...)`: the in-place wrist turn in this many IK targets
# `move_hand` solutions remembered, by IK parameters and pose, for every env of the process: most
# tasks start from one fixed pose, the bottle's side grasp from one per placement (i.e. per seed).
_PLACEMENTS: OrderedDict[bytes, np.ndarray] = OrderedDict()
PLACEMENTS_KEPT = 256


class DexSkillsSimEnv(gym.Env):
    """UR5 + Allegro in MuJoCo performing one DexSkills task (see module docstring)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(
        self,
        task: str,
        render_mode: str | None = "rgb_array",
        observation_width: int = 320,
        observation_height: int = 240,
        camera: str = "front",
        robot_config: UR5AllegroConfig | None = None,
        robot: UR5Allegro | None = None,
        features_per_step: bool = True,
    ):
        """`robot`: a connected sim `ur5_allegro` to act through instead of a new one (the
        `dexskills_expert` teleoperator's, built by `lerobot-record`); `close()` leaves it connected.
        `features_per_step=False` (a scripted recording, whose experts act on the state and the
        object pose): observations carry no `haptic_features`; `episode_haptic_features()` gives
        those of the episode's observations at once, the same numbers, computed in one batch."""
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"dexskills_sim render_mode must be 'rgb_array' or None, got {render_mode!r}")
        self.task = task
        self._task = make_task(task)
        self.task_description = self._task.description
        self.render_mode = render_mode
        self._size, self._camera = (observation_height, observation_width), camera
        config = robot.config if robot else robot_config or UR5AllegroConfig(id="dexskills_sim", backend="sim")
        if config.resolved_backend != "sim":
            raise ValueError("dexskills_sim runs the simulator: robot_config.backend must be 'sim' or 'auto'")
        self.metadata = {**self.metadata, "render_fps": config.fps}
        self._owns_robot = robot is None
        self.robot = robot or UR5Allegro(config)
        if self._owns_robot:
            self.robot.connect(discoverable=False)
        elif not robot.is_connected:
            raise ValueError("dexskills_sim: the robot passed in must be connected")
        self.sim = self.robot.backend
        self._features = HapticFeatureExtractor()
        self.features_per_step = features_per_step
        self._prep_samples: deque[dict[str, np.ndarray]] = deque(maxlen=LAG)  # see run_expert
        self._renderer: mujoco.Renderer | None = None
        m = self.sim.model
        self._flange = m.site(EE_LINK).id
        self._object_geoms = {o.name: {g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(o.name).id}
                              for o in OBJECTS}  # fmt: skip
        box = lambda n: gym.spaces.Box(-np.inf, np.inf, (n,), np.float32)  # noqa: E731
        self.observation_space = gym.spaces.Dict(
            {"agent_pos": box(STATE_DIM), "haptic_features": box(FEATURE_DIM), "environment_state": box(ENV_STATE_DIM),
             "skills_done": box(1)}
        )
        limit = np.array([config.max_ee_step_m] * 3 + [config.max_ee_step_rad] * 3
                         + [config.max_fingertip_step_m] * 12, dtype=np.float32)  # fmt: skip
        self.action_space = gym.spaces.Box(-limit, limit, dtype=np.float32)
        self._noise_std = np.zeros(len(ACTION_KEYS))  # set by reset(options={"action_noise": f})
        # Where the experts run at reset resume from when another task started alike (None: always run).
        self.prep_cache: PrepCache | None = PREP_CACHE

    # --- simulator helpers the tasks use -------------------------------------------------
    def object_pos(self, name: str) -> np.ndarray:
        return self.sim.data.body(name).xpos.copy()

    def object_rot(self, name: str) -> np.ndarray:
        return self.sim.data.body(name).xmat.reshape(3, 3).copy()

    def flange_pos(self) -> np.ndarray:
        return self.sim.data.site_xpos[self._flange].copy()

    def contacts(self) -> np.ndarray:
        """The robot's latest contact flags (4,), as the policy sees them."""
        return self._last_state[20:24] > 0.5

    def fingertips_on(self, name: str) -> int:
        """How many fingertip pads are in contact with object `name` (simulator contacts)."""
        geoms, d = self._object_geoms[name], self.sim.data
        tips = set(self.sim._tip_geom.tolist())
        return len({g1 if g1 in tips else g2 for g1, g2 in zip(d.contact.geom1, d.contact.geom2, strict=True)
                    if (g1 in tips and g2 in geoms) or (g2 in tips and g1 in geoms)})  # fmt: skip

    def touching(self, name: str) -> bool:
        """Whether a fingertip contact flag is on and some fingertip touches object `name`."""
        return bool(self.fingertips_on(name) and self.contacts().any())

    def place_object(self, name: str, xy: tuple[float, float], yaw: float, lying: bool = False) -> None:
        """Put object `name` at rest on the table at `xy`, rotated by `yaw` about z; `lying`: on
        its side, its z axis (the bottle's mouth) along +y turned by `yaw`."""
        spec = next(o for o in OBJECTS if o.name == name)
        if lying:
            quat = (Rotation.from_rotvec([0.0, 0.0, yaw]) * Rotation.from_rotvec([-np.pi / 2, 0.0, 0.0])).as_quat()
            self._set_free(name, np.array([*xy, spec.size[1] / 2 + 1e-4]), quat=np.roll(quat, 1))  # (w, x, y, z)
        else:
            self._set_free(name, np.array([*xy, spec.size[2] / 2 + 1e-4]), yaw)

    def _set_free(self, name: str, pos: np.ndarray, yaw: float = 0.0, quat: np.ndarray | None = None) -> None:
        joint = self.sim.model.joint(f"{name}_free")
        adr, dof = joint.qposadr[0], joint.dofadr[0]
        q = quat if quat is not None else np.array([np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)])
        self.sim.data.qpos[adr : adr + 7] = [*pos, *q]
        self.sim.data.qvel[dof : dof + 6] = 0.0

    def fill(self, container: str) -> None:
        """Put the spheres at rest inside `container` (the bottle or the package), wherever it
        lies: stacked on the bottle's floor, in a row along the package's closed end."""
        mujoco.mj_kinematics(self.sim.model, self.sim.data)
        base, rot = self.object_pos(container), self.object_rot(container)
        for i in range(N_SPHERES):
            if container == BOTTLE.name:
                layer, k = divmod(i, 4)
                local = np.array([0.012 * (1 if k % 2 else -1), 0.012 * (1 if k // 2 else -1),
                                  -BOTTLE.size[2] / 2 + 0.015 + 0.02 * layer])  # fmt: skip
            else:
                column, side = divmod(i, 2)
                local = np.array([PACKAGE.size[0] / 2 - 0.014 - 0.018 * column, 0.013 * (1 if side else -1),
                                  -PACKAGE.size[2] / 2 + PACKAGE_WALL + SPHERE_RADIUS + 5e-4])  # fmt: skip
            self._set_free(f"sphere_{i}", base + rot @ local)

    def move_hand(self, flange_pos: np.ndarray, flange_rot: np.ndarray, hand: np.ndarray,
                  turned_from: np.ndarray | None = None) -> None:  # fmt: skip
        """Put the robot (never an object) at the IK solution of a flange pose with hand
        joints `hand`, the same solution whatever pose the robot was in. With `turned_from`
        (a flange orientation), the solution the wrist reaches turning from it in place: the
        arm branch a chain that turns the wrist between skills stays on (`envs.reorient`)."""
        key = repr(self.robot.kinematics.ik).encode() + b"".join(np.asarray(a, dtype=np.float64).tobytes() for a in (
            flange_pos, flange_rot, hand, *(() if turned_from is None else (turned_from,))))  # fmt: skip
        if key not in _PLACEMENTS:  # the IK from afar is deterministic: solved once per pose
            _PLACEMENTS[key] = self._solve_placement(flange_pos, flange_rot, hand, turned_from)
            if len(_PLACEMENTS) > PLACEMENTS_KEPT:
                _PLACEMENTS.popitem(last=False)
        _PLACEMENTS.move_to_end(key)
        self.sim.set_robot(_PLACEMENTS[key])
        self.robot.sync_targets()

    def _solve_placement(self, flange_pos: np.ndarray, flange_rot: np.ndarray, hand: np.ndarray,
                         turned_from: np.ndarray | None) -> np.ndarray:  # fmt: skip
        """`move_hand`'s joint angles (22,)."""
        kinematics = self.robot.kinematics
        if turned_from is None:
            return kinematics.solve_from_afar(hand, flange_pos, flange_rot)
        q = kinematics.solve_from_afar(hand, flange_pos, turned_from)
        tips, turn = kinematics.state(q).tips_in_palm, Rotation.from_matrix(flange_rot @ turned_from.T).as_rotvec()
        for i in range(1, TURN_STEPS + 1):
            rot = Rotation.from_rotvec(turn * i / TURN_STEPS).as_matrix() @ turned_from
            for _ in range(3):
                q = kinematics.solve(q, flange_pos, rot, tips)
        return q

    def run_expert(self, controller: ScriptedController, done: Callable[[], bool], max_steps: int) -> int:
        """Act with `controller` through the robot (as an episode would) until `done()` or
        `max_steps`: how a task reaches a starting state that needs a skill done first, e.g. a
        grasp, never by teleporting an object into the hand. Returns the steps taken.

        Its last LAG samples become the feature history the episode's first frames are computed
        against (`reset`): a skill handed over mid-motion starts with the velocities of that
        motion, as it does after the previous skill in a long-horizon task, not with the zeros
        of a recording that starts at rest."""
        for step in range(max_steps):
            if done():
                return step
            robot_observation = self.robot.get_observation()
            self._prep_samples.append(raw_frame(robot_observation))
            obs = self.observation_of(robot_observation, with_features=False)  # the experts act on the state and the object pose
            action = self.perturbed(controller.act(obs["agent_pos"], obs["environment_state"]))
            self.robot.send_action(dict(zip(ACTION_KEYS, action.tolist(), strict=True)))
        return max_steps

    def run_prep(self, task: Task, expert: ChainExpert) -> int:
        """`run_expert` of `task`'s chain of preceding skills, judged by the task, within its
        `prep_budget`; resumed from `prep_cache` where a run that started alike reached a
        skill boundary (the same result either way). Returns the steps taken."""
        if self.prep_cache is None:
            return self.run_expert(expert, lambda: task.is_success(self), task.prep_budget)
        return self.prep_cache.run(self, task, expert)

    def start_key(self, expert: ChainExpert) -> bytes:
        """Everything a run of `expert` from here depends on, as bytes (`prep_cache`): the robot's
        configuration (the scene has none), simulator, robot and noise state, the chain's start."""
        _, flange_rot, expert_rng = expert.boundary_state()
        q_target, tactile, _ = self.robot.control_state()
        arrays = (self.sim.physics_state(), q_target, tactile, self._noise_std, flange_rot)
        text = repr((self.robot.config, self._noise_rng.bit_generator.state, expert_rng, expert.start_hand))
        return b"".join(np.asarray(a, dtype=np.float64).tobytes() for a in arrays) + text.encode()

    def boundary_state(self) -> tuple:
        """The env's state between two steps of `run_expert`, for `restore_boundary_state`."""
        return (self.sim.checkpoint(), self.robot.control_state(), list(self._prep_samples),
                self._noise_rng.bit_generator.state, self._last_state.copy())  # fmt: skip

    def restore_boundary_state(self, state: tuple) -> None:
        checkpoint, control, samples, noise_state, last_state = state
        self.sim.restore(checkpoint)
        self.robot.restore_control_state(control)
        self._prep_samples.clear()
        self._prep_samples.extend(samples)
        self._noise_rng.bit_generator.state = noise_state
        self._last_state = last_state.copy()

    def perturbed(self, action: np.ndarray) -> np.ndarray:
        """`action` plus this episode's action noise (module docstring); unchanged without it."""
        if not self._noise_std.any():
            return action
        return action + self._noise_rng.normal(0.0, self._noise_std)

    # --- gymnasium API --------------------------------------------------------------------
    @property
    def task_spec(self) -> Task:
        """The task object: its expert and success judge, for an agent that acts through the
        robot itself (the `dexskills_expert` teleoperator under lerobot-record)."""
        return self._task

    def object_pose(self) -> np.ndarray:
        """The task object's position and (x, y, z, w) quaternion (7,)."""
        return self.sim.body_pose(self._task.object_name)

    def _observe(self, with_features: bool = True) -> dict[str, np.ndarray]:
        return self.observation_of(self.robot.get_observation(), with_features)

    def observation_of(self, robot_observation: dict[str, float], with_features: bool = True) -> dict[str, np.ndarray]:
        """The robot's latest observation in the release's layout and the object pose (with the
        start pose of the episode, the current one while the task is still setting up). Steps
        the feature extractor: call once per control step (with `features_per_step=False` the
        features are left to `episode_haptic_features()`). Without features (no
        `haptic_features`), the extractor is not stepped: for the steps run at reset."""
        frame = raw_frame(robot_observation)
        if with_features and self.features_per_step:
            state, features = self._features.step(frame)
        elif with_features:
            state, features = self._features.step_deferred(frame), None
        else:
            state, features = self._features.state_only(frame), None
        self._last_state = state
        pose = self.object_pose()
        obs = {"agent_pos": state.astype(np.float32)}
        if features is not None:
            obs["haptic_features"] = features.astype(np.float32)
        obs["environment_state"] = np.concatenate([pose, getattr(self, "_start_pose", pose)]).astype(np.float32)
        return obs

    def episode_haptic_features(self) -> np.ndarray:
        """`haptic_features` [N, 83] (float32) of the observations since `reset()` or the last
        call, in order, with `features_per_step=False` (`__init__`)."""
        if self.features_per_step:
            raise RuntimeError("dexskills_sim: the observations carry their haptic_features (features_per_step=True)")
        return self._features.deferred_features().astype(np.float32)

    def _with_progress(self, obs: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """`obs` with `skills_done`: how many of the task's skills have their goal met, in order."""
        return obs | {"skills_done": np.array([float(self._task.skills_done)], dtype=np.float32)}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if not self.robot.is_connected:
            raise RuntimeError("dexskills_sim: reset() on a closed env; make a new one")
        super().reset(seed=seed)
        self.sim.reset()  # the home pose: reset(seed) depends on nothing that ran before
        self.robot.sync_targets()
        self.__dict__.pop("_start_pose", None)  # the experts run at reset see this episode's poses only
        noise = float((options or {}).get("action_noise", 0.0))
        if not 0.0 <= noise < 1.0:
            raise ValueError(f"dexskills_sim reset: action_noise is a fraction of the per-step caps in [0, 1), got {noise}")
        self._noise_std = noise * np.r_[self.action_space.high[:6], np.zeros(len(ACTION_KEYS) - 6)]
        self._noise_rng = np.random.default_rng(None if seed is None else [seed, NOISE_STREAM])
        self._prep_samples.clear()
        self._task.reset(self, self.np_random)  # may run an expert (targets then stay as it left them)
        mujoco.mj_forward(self.sim.model, self.sim.data)
        self._features.reset()
        for sample in self._prep_samples:  # the experts' last samples: the velocities they leave (run_expert)
            self._features.remember(sample)
        self._start_pose = self.object_pose()
        obs = self._observe()
        success = self._task.is_success(self)
        self._ended = success
        return self._with_progress(obs), {"is_success": success, "task": self.task}

    def _checked_action(self, action) -> np.ndarray:
        """The action as 18 floats; anything else (another shape, strings, booleans) is an error
        naming what was expected, never reshaped or cast into something else."""
        arr = np.asarray(action)
        if arr.dtype.kind not in "fiu":
            raise ValueError(f"dexskills_sim action must be {len(ACTION_KEYS)} numbers ({', '.join(ACTION_KEYS[:2])}, ...), "
                             f"got dtype {arr.dtype}")
        if arr.shape != (len(ACTION_KEYS),):
            raise ValueError(f"dexskills_sim action must have shape ({len(ACTION_KEYS)},), got {arr.shape}")
        return arr.astype(np.float64)

    def step(self, action: np.ndarray):
        if not self.robot.is_connected:
            raise RuntimeError("dexskills_sim: step() on a closed env; make a new one")
        if not hasattr(self, "_ended"):
            raise RuntimeError("dexskills_sim: step() before reset(); call reset(seed=...) first")
        if self._ended:
            # Gymnasium leaves stepping a finished episode undefined; here it is refused (the task's
            # success would be re-judged on a state past its end). Vector envs reset it themselves.
            raise RuntimeError("dexskills_sim: the episode has ended (its task succeeded); call reset() before step()")
        action = self._checked_action(action)
        sent = self.robot.send_action(dict(zip(ACTION_KEYS, action.tolist(), strict=True)))
        obs = self._observe()
        success = self._task.is_success(self)
        self._ended = success
        info = {"is_success": success, "task": self.task,
                "sent_action": np.array([sent[k] for k in ACTION_KEYS], dtype=np.float32)}  # after the robot's safety
        return self._with_progress(obs), float(success), success, False, info

    def render(self) -> np.ndarray:
        """An RGB frame (H, W, 3) from the scene camera; needs a GL backend (MUJOCO_GL=egl)."""
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(self.sim.model, *self._size)
            except Exception as e:  # the GL error types differ per backend
                raise RuntimeError(
                    f"dexskills_sim cannot render: no working OpenGL backend (MUJOCO_GL="
                    f"{os.environ.get('MUJOCO_GL', 'unset')!r}: {e}). Set MUJOCO_GL=egl (GPU or Mesa EGL) "
                    "or MUJOCO_GL=osmesa, or pass render_mode=None and do not call render()."
                ) from e
        self._renderer.update_scene(self.sim.data, camera=self._camera)
        return self._renderer.render()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        if self._owns_robot and self.robot.is_connected:
            self.robot.disconnect()
