"""The batched tracking task: many simulated parallel robots, one agent axis, no Python loop over
envs.

:class:`RobotBatchEnv` (also named :class:`AgileEyeBatchEnv`, its default robot) is what the
learners train on and what the PettingZoo, Gymnasium and vector environments are built from. Its
``robot`` is the Agile Eye (``None``, ``"agile_eye"`` or an Agile Eye robot file: its class
:class:`masac.robots.agile_eye.sim.AgileEyeSim`, with its disturbance bed) or any other robot of
:mod:`masac.robots` (``"delta"`` or a Delta robot file: :func:`masac.robots.make_batch`); both
run the same native episodes (``RobotSimBatch``); above the simulator nothing here names a robot: the agents
are one per motor (``dof`` of them), the shared dynamic state ``s_d`` is the simulator's (the
Agile Eye's bed; empty for a robot on a fixed base). One call of :meth:`step` advances every robot by one control
period through one call of the Rust simulator, computes every agent's reward with the task's
reward function (Rust), and resets finished robots in the same step (Gymnasium's ``SAME_STEP``
autoreset: the observation returned for a finished robot is the first of its next episode, and
the last one of the finished episode is in ``info["final_obs"]``).

Observation of agent i at control step k (``observation="tracking"``, the default)::

    (theta_i(t_k), thetadot_i(t_k), theta_ref_i(t_k+1), theta_ref_i(t_k+2), s_d(t_k))

the agent's motor angle and speed, its reference for the instant it steers to and the one after
(a short preview, so the reference's rate is visible), and the shared dynamic state ``s_d``: the
Agile Eye's bed's (roll, pitch, yaw) and their rates (nothing for a robot on a fixed base). With ``previous_action=True`` the agent's own last
action ``a_i(t_{k-1})`` (clipped to [-1, 1]; zero at an episode's first step) comes between the
preview and ``s_d``: under actuation delay the motors act on it, so the state stays Markov.
With ``history=H`` the references of the current and the ``H - 1`` previous instants
(``theta_ref_i(t_k)``, ..., ``theta_ref_i(t_k-H+1)``, as they were shown, IK noise included)
follow the preview: with samples on both sides of ``t_k+1`` a policy can estimate the clean
reference from the noisy ones.
``observation="paper"`` drops the two reference values, as in the paper (whose agents are "not
aware" of the reference). With ``agents="single"`` one agent commands all three motors and
observes ``(theta, thetadot, ref(t_k+1), ref(t_k+2), s_d)`` of all three legs (18 values; 12 in
``paper`` mode).

Reward of agent i for step k: ``r_i = -scale * |theta_i(t_k+1) - theta_ref_i(t_k+1)|`` (``l1``,
the paper's Eq. 13) against the reference it was shown, IK noise included (``reward_target=
"shown"``, the default). With ``reward_target="clean"`` the reward compares the same angle with
the noise-free reference of ``t_{k+1}``, the one the tracking metric uses: a training signal only
(the agents still observe the noisy references). Against the shown reference the best policy
chases the noise, whose draws it sees, and so cannot track the trajectory much better than the
noise allows (an RMSE sum near 0.006 rad with the default noise); against the clean one,
filtering the noise pays.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from masac import task
from masac._arrays import as_f64
from masac.errors import ConfigError, InvalidValueError, NonFiniteError, ShapeError
from masac.reference_fit import fit_weights

#: Why an episode was truncated, by the integer code that the environments report
#: (``info["reason"]`` of the batch env, ``truncation_reason`` in the infos of the others).
TRUNCATION_REASONS = {0: "none", 1: "time_limit", 2: "position_limit", 3: "numerical_failure"}
OBSERVATION_MODES = ("tracking", "paper")
AGENT_GROUPINGS = ("per_limb", "single")
#: reference instants in an observation, relative to the current control step (the default)
PREVIEW = (1, 2)
#: what residual control adds the agents' actions to
RESIDUAL_BASES = (
    None,
    "torque-pid",
    "pd-gravity",
    "computed-torque",
    "pd-gravity-robust",
    "computed-torque-robust",
    "computed-torque-preview",
    "pid-torque-preview",
    "pd-torque-preview",
)
#: the residual bases of every robot: the joint-space baselines of :mod:`masac.robots.controllers`
#: with the robot's own gains (the others are tuned for the Agile Eye)
ROBOT_RESIDUAL_BASES = (None, "torque-pid", "pd-gravity", "computed-torque", "computed-torque-preview")
#: which reference the reward compares the motor angles with (see the module docs)
REWARD_TARGETS = ("shown", "clean")
#: how the observed reference samples become network inputs (``reference_features``)
REFERENCE_FEATURES = ("steps", "fit")


class RobotBatchEnv:
    """``num_envs`` parallel robots tracking references, with an agent axis.

    Args:
        num_envs: robots simulated side by side (one Rust call steps them all).
        agents: ``"per_limb"`` (one agent per motor, three for the Agile Eye and the Delta:
            MASAC) or ``"single"`` (one agent commanding every motor: SAC).
        observation: ``"tracking"`` (default) or ``"paper"``; see the module docs.
        control_mode: ``"torque"`` (actions scale ``torque_limit``) or ``"velocity"``
            (actions scale ``velocity_limit``; the motor's servo tracks that speed).
        bed: whether the Agile Eye's disturbance bed moves (``None``: the robot's default,
            moving for the Agile Eye; a robot without a bed refuses ``True``).
        reference: ``"random"`` (a random smooth trajectory per episode); for the Agile Eye a
            user trajectory of camera-frame Euler angles ``(T, 3)`` or rotation matrices
            ``(T, 3, 3)`` sampled at the control period; for another robot a named path of its
            own (the Delta: ``"home"``, ``"adept"``, ``"circle"``, ``"figure_eight"``).
        episode_steps: control steps per episode (default: the robot file's ``episode_steps``).
        reward: ``"l1"`` (paper Eq. 13) or ``"l2"``; ``reward_scale`` multiplies it.
        seed: seed of the whole batch (env ``i`` of episode ``e`` is seeded from it).
        robot: which robot (:func:`masac.robots.robot_kind`): ``None`` (the Agile Eye of the
            package's robot file), a name of :func:`masac.robots.available_robots`
            (``"agile_eye"``, ``"delta"``), or a robot file (a path; for the Agile Eye also TOML
            text or a dict).
        physics_dt, control_period: replace the robot file's physics step and control period
            (s; any robot, checked by its rules, the error naming the argument).
        autoreset: reset finished robots inside :meth:`step` (``SAME_STEP``); with ``False`` a
            finished robot keeps its last state until :meth:`reset`.
        num_threads: threads of the simulator spreading the robots (1: the calling thread,
            default; 0: all cores); passed to :class:`masac.robots.agile_eye.sim.AgileEyeSim`.
            Results do not depend on it.
        perturb: model error of the simulated robot, a preset name (``"payload"``,
            ``"mismatch"``, ``"delay"``, ``"noise"``, ``"all"``) or a dict of fields
            (``docs/model_error.md``); passed to :class:`masac.robots.agile_eye.sim.AgileEyeSim`.
        randomize: domain randomization, a new perturbed robot each episode (``"default"`` or
            ``True``, or a dict of ``[low, high]`` ranges); each step's ``info["robot"]`` holds
            every robot's drawn parameters.

        preview: reference samples ahead in the ``tracking`` observation (``t_{k+1}`` ..
            ``t_{k+preview}``, >= 2; default 2). A longer preview lets a policy anticipate the
            trajectory and average the references' IK noise away.
        history: reference samples of the present and the past in the ``tracking``
            observation, after the preview: ``t_k``, ``t_k-1`` .. ``t_k-history+1`` (0..50;
            default 0, none). Before an episode's start its first reference stands in.
        reference_features: how the observed reference samples become network inputs
            (:meth:`normalize`; the observation itself is the same): ``"steps"`` (default) the
            first preview sample as a tracking error and every other as its change from its
            neighbour; ``"fit"``: a least-squares quadratic through all of them, as its
            position (a tracking error), velocity and acceleration at ``t_k+1``, then the fit's
            residuals, so that the networks start from the reference with its noise averaged
            away (needs ``preview + history >= 3``).
        residual: ``None``, or the base controller of residual control, run inside the env on
            the observation it shows, to which the agents' actions are added, so that learning
            starts from the base's tracking: ``"torque-pid"`` (model-free, masac's
            :class:`~masac.agents.pid.TorquePID` with its default gains), PD + gravity
            compensation (``"pd-gravity"``) or computed torque (``"computed-torque"``,
            :class:`~masac.controllers.ComputedTorque`) with their nominal gains; on every
            robot these three and ``"computed-torque-preview"`` (:data:`ROBOT_RESIDUAL_BASES`:
            the joint-space baselines of :mod:`masac.robots.controllers` with the robot's own
            gains, reading its simulator; the last needs ``preview >= 10``);
            on the Agile Eye also a model-based baseline with the gains tuned for model error
            (:mod:`masac.controllers.robust_gains`): ``"pd-gravity-robust"``,
            ``"computed-torque-robust"``, or computed torque whose filter reads the whole
            preview (``"computed-torque-preview"``, needs ``preview >= 10``); the model-based
            bases use the nominal model. ``"pid-torque-preview"`` and ``"pd-torque-preview"`` are
            model-free: the torque PID on a fit of the whole preview, and the same without its
            integral (:data:`~masac.agents.pid.PREVIEW_PID_GAINS`, ``PREVIEW_PD_GAINS``; both
            need ``preview >= 10``). Torque
            mode, tracking observation; not with Experience Assembling (which relabels the
            references the base reads).
        residual_scale: the agents' share of the torque range under ``residual`` (an action of
            1 adds ``residual_scale * torque_limit``); the sum is clipped to the torque limit.
        previous_action: add each agent's last action to its observation (default False; see
            the module docs). A policy can then learn the delay between its command and the
            motors' torque, which a robot with actuation delay (``perturb="delay"``, or
            ``randomize``) needs.
        reward_target: ``"shown"`` (default, the paper's: the noisy reference the agent was
            shown) or ``"clean"`` (the noise-free reference the tracking metric uses); see the
            module docs. Experience Assembling's relabelled rows are rewarded against the
            achieved states they take as references, which carry no IK noise either way.

    Observations carry the motor angles and speeds *as measured* (with the robot's encoder
    noise, if any); rewards, the replay buffer's achieved goals and the metric use the true
    angles.
    """

    def __init__(
        self,
        num_envs: int = 1,
        *,
        agents: str = "per_limb",
        observation: str = "tracking",
        control_mode: str = "torque",
        bed: bool | None = None,
        reference: Any = "random",
        episode_steps: int | None = None,
        reward: str = "l1",
        reward_scale: float = 1.0,
        seed: int | None = None,
        robot: str | None = None,
        physics_dt: float | None = None,
        control_period: float | None = None,
        autoreset: bool = True,
        num_threads: int = 1,
        perturb: Any = None,
        randomize: Any = None,
        preview: int = len(PREVIEW),
        residual: str | None = None,
        residual_scale: float = 0.2,
        reward_target: str = "shown",
        previous_action: bool = False,
        history: int = 0,
        reference_features: str = "steps",
    ):
        from masac.robots import make_batch, robot_kind
        from masac.robots.agile_eye.sim import AgileEyeSim

        if isinstance(preview, bool) or not isinstance(preview, (int, np.integer)) or not 2 <= preview <= 50:
            raise InvalidValueError(f"preview: expected an int in 2..50, got {preview!r}")
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) or not 0 <= history <= 50:
            raise InvalidValueError(f"history: expected an int in 0..50, got {history!r}")
        if history and observation != "tracking":
            raise InvalidValueError(
                "history: the 'paper' observation shows no reference; use observation='tracking'"
            )
        if reference_features not in REFERENCE_FEATURES:
            raise InvalidValueError(
                f"reference_features: expected one of {REFERENCE_FEATURES}, got {reference_features!r}"
            )
        if reference_features == "fit" and (observation != "tracking" or int(preview) + int(history) < 3):
            raise InvalidValueError(
                "reference_features: 'fit' fits a quadratic to the observed reference samples, which "
                f"needs the tracking observation and preview + history >= 3, got {int(preview) + int(history)}"
            )
        if residual not in RESIDUAL_BASES:
            raise InvalidValueError(f"residual: expected one of {RESIDUAL_BASES}, got {residual!r}")
        if residual is not None and (control_mode != "torque" or observation != "tracking"):
            raise InvalidValueError(
                "residual: the base controller needs control_mode='torque' and observation='tracking'"
            )
        if not (isinstance(residual_scale, (int, float)) and 0 < residual_scale <= 2):
            raise InvalidValueError(f"residual_scale: expected a number in (0, 2], got {residual_scale!r}")
        if reward_target not in REWARD_TARGETS:
            raise InvalidValueError(f"reward_target: expected one of {REWARD_TARGETS}, got {reward_target!r}")
        if not isinstance(previous_action, (bool, np.bool_)):
            raise InvalidValueError(f"previous_action: expected True or False, got {previous_action!r}")
        if agents not in AGENT_GROUPINGS:
            raise InvalidValueError(f"agents: expected one of {AGENT_GROUPINGS}, got {agents!r}")
        if observation not in OBSERVATION_MODES:
            raise InvalidValueError(f"observation: expected one of {OBSERVATION_MODES}, got {observation!r}")
        self.agents = agents
        self.observation = observation
        self.reward_kind = reward
        self.reward_scale = float(reward_scale)
        task.reward(np.zeros((1, 1)), np.zeros((1, 1)), reward, self.reward_scale)  # validates
        self._settings = dict(
            agents=agents,
            observation=observation,
            control_mode=control_mode,
            bed=bool(bed),
            episode_steps=episode_steps,
            reward=reward,
            reward_scale=self.reward_scale,
            robot=robot,
            physics_dt=physics_dt,
            control_period=control_period,
            num_threads=int(num_threads),
            perturb=perturb,
            randomize=randomize,
            preview=int(preview),
            residual=residual,
            residual_scale=float(residual_scale),
            reward_target=reward_target,
            previous_action=bool(previous_action),
            history=int(history),
            reference_features=reference_features,
        )
        self.robot_name = robot_kind(robot)
        if self.robot_name == "agile_eye":
            bed = True if bed is None else bool(bed)
            self.sim = AgileEyeSim(
                num_envs=num_envs,
                control_mode=control_mode,
                bed=bed,
                reference=reference,
                seed=seed,
                robot=robot,
                physics_dt=physics_dt,
                control_period=control_period,
                num_threads=int(num_threads),
                perturb=perturb,
                randomize=randomize,
            )
        else:
            self._refuse_agile_eye_options(bed=bed)
            if residual not in ROBOT_RESIDUAL_BASES:
                raise InvalidValueError(
                    f"residual: the {self.robot_name} has the residual bases "
                    f"{ROBOT_RESIDUAL_BASES[1:]} (the others are tuned for the Agile Eye), got {residual!r}"
                )
            if not isinstance(reference, str):
                raise InvalidValueError(
                    f"reference: the {self.robot_name} takes a reference name ('random' or a named path), "
                    f"got {type(reference).__name__}"
                )
            bed = False
            self.sim = make_batch(
                robot,
                num_envs=num_envs,
                control_mode=control_mode,
                reference=reference,
                seed=seed,
                perturb=perturb,
                randomize=randomize,
                num_threads=int(num_threads),
                physics_dt=physics_dt,
                control_period=control_period,
            )
        self._settings["bed"] = bed
        #: ``(kp, kd)`` of a learner's PD prior (``actor_prior``) on this robot: the Agile Eye's
        #: torque PID gains, another robot's PD + gravity gains (:mod:`masac.robots.controllers`)
        if self.robot_name == "agile_eye":
            self.default_prior_gains = (20.0, 0.2)
        else:
            from masac.robots.controllers import PDGravity

            pd = PDGravity()  # its defaults are the gains tuned for the Delta
            self.default_prior_gains = (pd.kp, pd.kd)
        self.randomized = randomize is not None and randomize is not False
        self.num_envs = int(num_envs)
        self.control_mode = control_mode
        limits = self.sim.limits
        scale = np.asarray(
            limits["torque_limit" if control_mode == "torque" else "velocity_limit"], dtype=np.float64
        )
        #: what an action of 1 commands (N m or rad/s): one number, or one per motor where they differ
        self.action_scale = float(scale.flat[0]) if np.all(scale == scale.flat[0]) else scale
        # 0 is not "the default" (None is): a length of 0 is refused like any other below 1
        self.episode_steps = int(self.sim.episode_steps if episode_steps is None else episode_steps)
        if self.episode_steps < 1:
            raise InvalidValueError(f"episode_steps: expected an integer >= 1, got {episode_steps}")
        #: motors of the robot (one agent each with ``agents="per_limb"``)
        self.dof = int(self.sim.theta.shape[1])
        self.num_agents = self.dof if agents == "per_limb" else 1
        self.legs_per_agent = 1 if agents == "per_limb" else self.dof
        L = self.legs_per_agent
        self.preview = tuple(range(1, int(preview) + 1)) if observation == "tracking" else ()
        #: offsets of the observed present and past references (0, -1, ...; empty by default)
        self.history = tuple(range(0, -int(history), -1))
        #: offsets of every reference sample an agent observes, in order: preview, then history
        self.reference_offsets = (*self.preview, *self.history)
        self.residual = residual
        self.residual_scale = float(residual_scale)
        self.reward_target = reward_target
        self.previous_action = bool(previous_action)
        # per agent: o = (theta, thetadot[, last action]) of its legs; ref = (theta_ref(t_k),
        # previews..., history...); o is what the replay buffer stores as the agent's own
        # observation
        self.own_obs_dim = (3 if self.previous_action else 2) * L
        self.achieved_dim = L
        W = len(self.reference_offsets)
        self.ref_dim = L * (1 + W)
        self.dyn_dim = int(self.sim.s_d.shape[1])
        self.agent_obs_dim = self.own_obs_dim + L * W + self.dyn_dim
        self.agent_act_dim = L
        #: each robot's last actions, clipped (zero at an episode's start); observed only with
        #: ``previous_action``
        self._last_action = np.zeros((self.num_envs, self.num_agents, L))
        self.autoreset = bool(autoreset)
        self._seed = seed
        #: episodes started by each robot under the current seed (None: none yet)
        self._episode_counter_of: np.ndarray | None = None
        self._episode_counter = 0
        self._current: dict[str, np.ndarray] | None = None
        self.episode_id = np.zeros(self.num_envs, dtype=np.int64)
        self.step_in_episode = np.zeros(self.num_envs, dtype=np.int64)
        self._feature = self._feature_matrix()
        self._base = None
        if residual is not None:
            from masac.training import make_controller

            # the baselines by their names (the torque PID's is "pid-torque" there); a base that
            # cannot run on this env (a preview too short for it) is refused as the residual's
            try:
                self._base = make_controller("pid-torque" if residual == "torque-pid" else residual, self)
            except InvalidValueError as e:
                raise InvalidValueError(f"residual: {residual!r} cannot run on this env: {e}") from None

    def _refuse_agile_eye_options(self, **given: Any) -> None:
        """Options only the Agile Eye's simulator has, refused for another robot by name."""
        why = {"bed": "has no disturbance bed"}
        for name, value in given.items():
            if value is not None and value is not False:
                raise InvalidValueError(f"{name}: the {self.robot_name} {why[name]}, got {value!r}")

    # -----------------------------------------------------------------------------------------
    # observation layout
    # -----------------------------------------------------------------------------------------
    def _parts(self) -> dict[str, np.ndarray]:
        """The current state split as the buffer stores it (agent axis first after envs)."""
        n, A, L = self.num_envs, self.num_agents, self.legs_per_agent
        theta = self.sim.theta  # (n, dof), true
        seen, seen_rate = self.sim.measured_theta, self.sim.measured_thetadot  # as measured
        ref = self.sim.reference_window([0, *self.reference_offsets])  # (n, 1 + P + H, dof)
        own = [seen.reshape(n, A, L), seen_rate.reshape(n, A, L)]
        if self.previous_action:
            own.append(self._last_action)  # concatenate copies it
        o = np.concatenate(own, axis=-1)
        ref_a = ref.reshape(n, -1, A, L).transpose(0, 2, 1, 3).reshape(n, A, -1)
        dyn = self.sim.s_d  # (n, dyn_dim): the Agile Eye's bed angles and rates; empty for a fixed base
        return {"obs": o, "achieved": theta.reshape(n, A, L).copy(), "ref": ref_a, "dyn": dyn}

    @property
    def parts(self) -> dict[str, np.ndarray] | None:
        """The current state split as the replay buffer stores it (``obs``, ``achieved``,
        ``ref``, ``dyn``: see :meth:`compose`); ``None`` before the first :meth:`reset`."""
        return self._current

    def compose(self, parts: dict[str, np.ndarray], next: bool = False) -> np.ndarray:
        """Agent observations ``(batch, agents, agent_obs_dim)`` from stored parts (the env's own
        or a buffer sample's; ``next=True`` reads the ``next_*`` fields). The one place where an
        observation is assembled, so the buffer's relabelled rows give the same observations."""
        p = "next_" if next else ""
        o, ref, dyn = parts[p + "obs"], parts[p + "ref"], parts[p + "dyn"]
        B, A = o.shape[0], o.shape[1]
        preview = ref[..., self.achieved_dim :]  # the preview and the history
        d = np.broadcast_to(np.asarray(dyn).reshape(B, 1, -1), (B, A, self.dyn_dim))
        L2 = 2 * self.legs_per_agent  # (theta, thetadot); the last action, if any, follows
        pieces = [o[..., :L2], preview, o[..., L2:], d] if self.previous_action else [o, preview, d]
        return np.concatenate(pieces, axis=-1).astype(np.float64, copy=False)

    def decompose(self, obs) -> dict[str, np.ndarray | None]:
        """The inverse of :meth:`compose`: observations ``(batch, agents, agent_obs_dim)`` split
        per robot, motors in order: ``theta`` and ``thetadot`` ``(batch, dof)`` as measured,
        ``reference`` ``(batch, len(reference_offsets), dof)`` (the samples of
        :attr:`reference_offsets`: the preview ``t_k+1, t_k+2, ...``, then the history),
        ``last_action`` ``(batch, dof)`` (None unless ``previous_action``) and ``s_d``
        ``(batch, dyn_dim)``. The controllers that act on observations read them through it,
        so the layout is defined here only."""
        obs = np.asarray(obs, dtype=np.float64)
        B, A, L = obs.shape[0], self.num_agents, self.legs_per_agent
        W = len(self.reference_offsets)
        refs = obs[:, :, 2 * L : 2 * L + W * L].reshape(B, A, W, L).transpose(0, 2, 1, 3).reshape(B, W, A * L)
        after = 2 * L + W * L
        return {
            "theta": obs[:, :, :L].reshape(B, A * L),
            "thetadot": obs[:, :, L : 2 * L].reshape(B, A * L),
            "reference": refs,
            "last_action": obs[:, :, after : after + L].reshape(B, A * L) if self.previous_action else None,
            "s_d": np.ascontiguousarray(obs[:, 0, obs.shape[2] - self.dyn_dim :]),
        }

    def _feature_matrix(self) -> np.ndarray:
        """A fixed linear map of observations to network inputs of order one: speeds / 10, the
        reference preview as tracking errors (ref - theta) x 10 and its step-to-step change x 100
        (a rate in rad/s), the history (if observed) as the step-to-step change x 100 from each
        sample to the next newer one (``ref(t_k+1) - ref(t_k)``, ``ref(t_k) - ref(t_k-1)``, ...),
        the last action (if observed) as it is, the bed's angles x 5 and rates x 0.5 (the
        shared dynamic state ``s_d``: angles, then their rates)."""
        L, P, H = self.legs_per_agent, len(self.preview), len(self.history)
        D = self.agent_obs_dim
        M = np.zeros((D, D))
        for j in range(L):
            M[j, j] = 1.0  # theta
            M[L + j, L + j] = 0.1  # thetadot
            for k in range(P):
                row = 2 * L + k * L + j
                if k == 0:  # ref(t_k+1) - theta
                    M[row, row] = 10.0
                    M[row, j] = -10.0
                else:  # ref(t_k+1+k) - ref(t_k+k)
                    M[row, row] = 100.0
                    M[row, row - L] = -100.0
        for h in range(H):
            for j in range(L):
                row = 2 * L + (P + h) * L + j
                newer = 2 * L + j if h == 0 else row - L  # ref(t_k+1) for the present sample
                M[row, newer] = 100.0
                M[row, row] = -100.0
        if self._settings["reference_features"] == "fit":
            F = self._fit_features()
            for j in range(L):
                rows = 2 * L + np.arange(P + H) * L + j
                M[np.ix_(rows, rows)] = F
                M[rows, j] = 0.0
                M[rows[0], j] = -10.0  # fitted ref(t_k+1) - theta
        base = 2 * L + (P + H) * L
        if self.previous_action:
            for j in range(L):
                M[base + j, base + j] = 1.0
            base += L
        half = self.dyn_dim // 2
        for j in range(half):
            M[base + j, base + j] = 5.0
            M[base + half + j, base + half + j] = 0.5
        return M

    def _fit_features(self) -> np.ndarray:
        """``(R, R)``, R the observed reference samples: their features with
        ``reference_features="fit"``. The first three are a least-squares quadratic's position
        (x 10, as a tracking error with theta), velocity (rad/s x 1) and acceleration
        (rad/s^2 x 0.1) at ``t_k+1`` (:func:`masac.reference_fit.fit_weights`); the others are
        the residuals of the fit at the samples from the fourth on (x 10), small where the
        reference is smooth, so that the map stays invertible (the networks could still learn
        to read the noise, but do not start from it)."""
        offsets = np.asarray(self.reference_offsets, dtype=np.float64) - 1.0  # steps from t_k+1
        R = len(offsets)
        W = fit_weights(offsets)  # per step, per step^2
        dt = self.sim.control_period
        fitted = np.vander(offsets, 3, increasing=True) @ np.stack([W[0], W[1], W[2] / 2.0])
        F = np.zeros((R, R))
        F[0] = 10.0 * W[0]
        F[1] = W[1] / dt
        F[2] = 0.1 * W[2] / dt**2
        F[3:] = 10.0 * (np.eye(R) - fitted)[3:]
        return F

    def pd_prior(self, kp: float, kd: float, reference_weights=None) -> np.ndarray:
        """The matrix ``W`` ``(agent_obs_dim, agent_act_dim)`` for which ``normalize(obs) @ W``
        is each agent's PD command ``(kp (theta_ref(t_k+1) - theta) - kd thetadot) /
        torque_limit``, in action units: a learner's actors can start from it (the
        ``actor_prior`` option) and learn only what a PD misses. Model-free: the gains act on
        the observed angles, speeds and reference, no robot model is involved.

        ``reference_weights`` ``(len(reference_offsets),)``: ``theta_ref(t_k+1)`` is then the
        weighted sum of the observed reference samples (in :attr:`reference_offsets`' order; a
        fit that filters their noise, say); None: the first preview sample alone."""
        if self.control_mode != "torque" or self.observation != "tracking":
            raise InvalidValueError(
                "actor_prior: a PD prior needs control_mode='torque' and observation='tracking'"
            )
        L, D = self.legs_per_agent, self.agent_obs_dim
        R = len(self.reference_offsets)
        w = np.eye(R)[0] if reference_weights is None else np.asarray(reference_weights, dtype=np.float64)
        if w.shape != (R,) or not np.isfinite(w).all():
            raise ShapeError(f"reference_weights: expected {R} finite numbers, got shape {w.shape}")
        K = np.zeros((L, D))
        for j in range(L):
            for i in range(R):  # the reference samples, first preview sample (t_k+1) first
                K[j, 2 * L + i * L + j] = kp * w[i]
            K[j, j] = -kp
            K[j, L + j] = -kd
        return (K @ np.linalg.inv(self._feature)).T / self.action_scale

    def normalize(self, obs):
        """Network inputs from observations (NumPy or torch, ``(..., agent_obs_dim)``)."""
        try:
            import torch

            if isinstance(obs, torch.Tensor):
                return obs @ torch.as_tensor(self._feature.T, dtype=obs.dtype)
        except ImportError:  # pragma: no cover
            pass
        return np.asarray(obs) @ self._feature.T

    # -----------------------------------------------------------------------------------------
    # the episode loop
    # -----------------------------------------------------------------------------------------
    def _env_seeds(self, env_ids: np.ndarray) -> np.ndarray:
        # Episode e of env i gets a seed drawn from (seed, i, e): reproducible, independent of
        # how many envs run beside it.
        return np.array(
            [
                np.random.SeedSequence([self._seed, int(i), int(self._episode_counter_of[i])]).generate_state(
                    1, np.uint64
                )[0]
                % (2**63)
                for i in env_ids
            ],
            dtype=np.uint64,
        )

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Resets every robot (a new episode each); returns observations ``(num_envs, agents,
        agent_obs_dim)``.

        ``seed`` restarts the episode stream: episode ``e`` of robot ``i`` is then seeded from
        ``(seed, i, e)``. Without a seed the stream goes on: every robot starts its next episode
        (new reference, bed motion and initial state), so ``reset(seed=s)`` followed by unseeded
        resets is reproducible. The first reset of an env built without a seed draws one from
        the operating system's entropy."""
        if seed is not None:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise InvalidValueError(f"seed: expected a non-negative int or None, got {seed!r}")
            self._seed = int(seed)
            self._episode_counter_of = np.zeros(self.num_envs, dtype=np.int64)
        else:
            if self._seed is None:
                self._seed = int(np.random.SeedSequence().generate_state(1, np.uint64)[0] % (2**63))
            if self._episode_counter_of is None:
                self._episode_counter_of = np.zeros(self.num_envs, dtype=np.int64)
            else:
                self._episode_counter_of += 1
        ids = np.arange(self.num_envs)
        self.sim.reset(seed=self._env_seeds(ids), env_ids=None)
        self.episode_id = np.arange(self._episode_counter, self._episode_counter + self.num_envs)
        self._episode_counter += self.num_envs
        self.step_in_episode[:] = 0
        self._last_action[:] = 0.0
        self._current = self._parts()
        return self.compose(self._current)

    def _commands(self, actions) -> np.ndarray:
        a = as_f64("actions", actions)
        expected = (self.num_envs, self.num_agents, self.agent_act_dim)
        if a.shape != expected:
            raise ShapeError(f"actions: expected shape {expected}, got {a.shape}")
        if not np.isfinite(a).all():
            bad = np.argwhere(~np.isfinite(a))[0]
            raise NonFiniteError(f"actions: non-finite value for env {bad[0]}, agent {bad[1]}")
        return np.clip(a, -1.0, 1.0).reshape(self.num_envs, self.dof) * self.action_scale

    def _commands_with_base(self, actions, parts, episode_start=None) -> np.ndarray:
        """The motor commands of ``actions`` in the state ``parts``: the agents' commands, or
        under residual control the base controller's command on the observation of ``parts``
        plus the agents' share (clipped to the drives' limits). ``episode_start``: robots
        whose base controller starts a new episode here (the replay of
        :meth:`restore_episode_state`; :meth:`step` leaves it to the episode ids)."""
        commands = self._commands(actions)
        if self._base is None:
            return commands
        base, _ = self._base.predict(self.compose(parts), episode_start=episode_start)
        a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        total = np.clip(base + self.residual_scale * a, -1.0, 1.0)
        return total.reshape(self.num_envs, self.dof) * self.action_scale

    def step(self, actions):
        """Advances every robot one control period.

        Returns ``(obs, rewards, terminated, truncated, info)`` with ``rewards`` of shape
        ``(num_envs, agents)``, ``terminated`` (always False: the task has no terminal state)
        and ``truncated`` of shape ``(num_envs,)``. ``info`` holds arrays: ``reason`` (a code of
        :data:`TRUNCATION_REASONS`: 0 none, 1 time limit, 2 position limit, 3 numerical
        failure), ``theta_ref_clean``, the
        ``parts``/``next_parts`` of the transition for a replay buffer, and for finished robots
        ``final_obs``, the last observation of their episode.
        """
        if self._current is None:
            raise InvalidValueError("step: call reset() first")
        commands = self._commands_with_base(actions, self._current)
        shown = self._current["ref"]  # the references shown at t_k
        # AgileEyeSim.step would also build an observation that _parts reads anew
        self.sim.advance(commands)
        self._last_action = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
        nxt = self._parts()
        n, A, L = self.num_envs, self.num_agents, self.legs_per_agent
        if self.reward_target == "clean":
            target = self.sim.theta_ref_clean.reshape(n, A, L)  # the instant t_k+1 reached
        elif self.preview:
            target = shown[..., L : 2 * L]
        else:
            target = nxt["ref"][..., :L]
        rewards = (
            task.reward(
                nxt["achieved"].reshape(n, A, L, 1).reshape(n * A * L, 1),
                target.reshape(n * A * L, 1),
                self.reward_kind,
                self.reward_scale,
            )
            .reshape(n, A, L)
            .sum(-1)
        )
        self.step_in_episode += 1
        reason = np.zeros(n, dtype=np.int8)
        reason[self.step_in_episode >= self.episode_steps] = 1
        reason[self.sim.beyond_position_limit] = 2
        reason[self.sim.numerical_failure] = 3
        truncated = reason > 0
        terminated = np.zeros(n, dtype=bool)
        info: dict[str, Any] = {
            "reason": reason,
            "theta_ref_clean": self.sim.theta_ref_clean.copy(),
            "episode_id": self.episode_id.copy(),
            "step": self.step_in_episode.copy() - 1,
            "parts": self._current,
            "next_parts": nxt,
        }
        if self.randomized:
            # the robots of the episodes these transitions belong to (before any autoreset)
            info["robot"] = self.sim.perturbations
        obs = self.compose(nxt)
        if truncated.any() and self.autoreset:
            done = np.flatnonzero(truncated)
            info["final_obs"] = obs[done].copy()
            info["done_ids"] = done
            self._episode_counter_of[done] += 1
            self.sim.reset(seed=self._env_seeds(done), env_ids=done)
            self.episode_id[done] = np.arange(self._episode_counter, self._episode_counter + len(done))
            self._episode_counter += len(done)
            self.step_in_episode[done] = 0
            self._last_action[done] = 0.0
            # info["next_parts"] keeps the finished transitions; the new state starts new episodes
            self._current = self._parts()
            obs = self.compose(self._current)
        elif truncated.any():
            info["final_obs"] = obs[truncated].copy()
            info["done_ids"] = np.flatnonzero(truncated)
            self._current = nxt
        else:
            self._current = nxt
        return obs, rewards, terminated, truncated, info

    # -----------------------------------------------------------------------------------------
    # replay buffer plumbing
    # -----------------------------------------------------------------------------------------
    def make_buffer(self, capacity: int, ea=None, seed: int | None = None):
        """An :class:`masac.buffer.EABuffer` shaped for this env's agents, with the env's reward
        (``ea=None``: a plain replay buffer, no assembly)."""
        from dataclasses import replace

        from masac.buffer import EABuffer, EAConfig

        ea = EAConfig(enabled=False) if ea is None else ea
        if ea.enabled and self.residual is not None:
            raise InvalidValueError(
                "ea: Experience Assembling relabels the references that the "
                "residual's base controller reads; train a residual policy without EA"
            )
        ea = replace(ea, reward=self.reward_kind, reward_scale=self.reward_scale)
        return EABuffer(
            capacity,
            num_agents=self.num_agents,
            obs_dim=self.own_obs_dim,
            ref_dim=self.ref_dim,
            dyn_dim=self.dyn_dim,
            act_dim=self.agent_act_dim,
            ea=ea,
            seed=seed,
            achieved_dim=self.achieved_dim,
            layout="rows",
        )

    def store(self, buffer, actions, rewards, terminated, truncated, info) -> None:
        """Adds the transitions of the last :meth:`step` to ``buffer`` (one batched call)."""
        p, q = info["parts"], info["next_parts"]
        buffer.add(
            obs=p["obs"],
            achieved=p["achieved"],
            ref=p["ref"],
            dyn=p["dyn"],
            action=np.asarray(actions, dtype=np.float64).clip(-1, 1),
            reward=rewards,
            next_obs=q["obs"],
            next_achieved=q["achieved"],
            next_ref=q["ref"],
            next_dyn=q["dyn"],
            terminated=terminated,
            truncated=truncated,
            episode=info["episode_id"],
            step=info["step"],
        )

    # -----------------------------------------------------------------------------------------
    # resuming (a learner's checkpoint)
    # -----------------------------------------------------------------------------------------
    def episode_state(self) -> dict[str, Any]:
        """Where the batch is in its stream of episodes, as plain ints and lists: the seed,
        the episodes each robot has started, the episode ids and every robot's step in its
        episode. With the actions each robot was given since its episode began,
        :meth:`restore_episode_state` puts an env of the same settings in exactly this state."""
        if self._current is None:
            raise InvalidValueError("episode_state: call reset() first")
        return {
            "num_envs": self.num_envs,
            "seed": int(self._seed),
            "episode_counter": int(self._episode_counter),
            "episode_counter_of": [int(v) for v in self._episode_counter_of],
            "episode_id": [int(v) for v in self.episode_id],
            "step_in_episode": [int(v) for v in self.step_in_episode],
        }

    def restore_episode_state(self, state: dict[str, Any], actions) -> np.ndarray:
        """Rebuilds the state :meth:`episode_state` described and returns the observations.

        ``actions`` ``(num_envs, K, agents, agent_act_dim)``: row ``i`` holds, in its first
        ``state["step_in_episode"][i]`` entries, the actions robot ``i`` was given since its
        episode began. A robot's trajectory depends only on its episode's seed and its
        commands, so every robot is reset with its episode's seed and replayed, all in one
        batch: robot ``i`` is reset ``K_max - k_i`` steps into the replay and then given its
        ``k_i`` actions (before that it is stepped with zero commands, which its reset
        discards). The result is bit for bit the state the actions first led to."""
        if int(state["num_envs"]) != self.num_envs:
            raise InvalidValueError(
                f"state: saved for {state['num_envs']} robots, the env has {self.num_envs}"
            )
        k = np.asarray(state["step_in_episode"], dtype=np.int64)
        acts = np.asarray(actions, dtype=np.float64)
        n, A, L = self.num_envs, self.num_agents, self.agent_act_dim
        if (
            acts.ndim != 4
            or acts.shape[0] != n
            or acts.shape[2:] != (A, L)
            or acts.shape[1] < k.max(initial=0)
        ):
            raise ShapeError(
                f"actions: expected shape ({n}, >= {k.max(initial=0)}, {A}, {L}), got {acts.shape}"
            )
        self._seed = int(state["seed"])
        self._episode_counter = int(state["episode_counter"])
        self._episode_counter_of = np.asarray(state["episode_counter_of"], dtype=np.int64).copy()
        self.episode_id = np.asarray(state["episode_id"], dtype=np.int64).copy()
        seeds = self._env_seeds(np.arange(n))
        T = int(k.max(initial=0))
        start = T - k  # replay step at which robot i resets
        if self._base is not None:
            self._base.bind(self)  # the residual's base controller replays with its robots
        for t in range(T + 1):
            ids = np.flatnonzero(start == t)
            if ids.size:
                self.sim.reset(seed=seeds[ids], env_ids=ids)
            if t == T:
                break
            a = np.zeros((n, A, L))
            on = start <= t
            a[on] = acts[np.flatnonzero(on), t - start[on]]
            commands = self._commands_with_base(a, self._parts(), episode_start=start == t)
            # robots yet to start are stepped idle; their reset discards it
            commands[~on] = 0.0
            self.sim.advance(commands)
        self.step_in_episode = k.copy()
        self._last_action = np.zeros((n, A, L))
        has = np.flatnonzero(k > 0)
        self._last_action[has] = np.clip(acts[has, k[has] - 1], -1.0, 1.0)
        self._current = self._parts()
        return self.compose(self._current)

    # -----------------------------------------------------------------------------------------
    def spec_dict(self) -> dict[str, Any]:
        """The settings that rebuild this env (for saved models)."""
        return dict(self._settings)

    @classmethod
    def from_spec_dict(cls, d: dict[str, Any], num_envs: int = 1, seed: int | None = None, **overrides: Any):
        """An env of the settings ``d`` (:meth:`spec_dict`'s, a saved model's) with
        ``overrides`` (keywords of the constructor) on top. Settings the constructor does not
        take (from a file of another version) raise a ``ConfigError`` naming them."""
        import inspect

        settings = {**d, **overrides}
        known = set(inspect.signature(cls.__init__).parameters) - {"self", "num_envs", "seed"}
        unknown = sorted(set(settings) - known)
        if unknown:
            raise ConfigError(
                f"env settings: unknown setting(s) {unknown}; this version of masac knows {sorted(known)}"
            )
        return cls(num_envs=num_envs, seed=seed, **settings)


#: The batch env under the name of its default robot (the Agile Eye), as saved models and the
#: paper's scripts call it.
AgileEyeBatchEnv = RobotBatchEnv
