"""Type stubs of masac._native (the Rust core). Use the wrappers in masac.* instead."""

import os
from typing import Any

import numpy as np
from numpy.typing import NDArray

__version__: str

def ik(r: NDArray[np.float64], working_mode: int = 0) -> NDArray[np.float64]: ...
def fk(theta: NDArray[np.float64], r_ref: NDArray[np.float64] | None = None) -> NDArray[np.float64]: ...
def jacobian(theta: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]: ...
def closure_residual(theta: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]: ...
def joint_axes(theta: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]: ...
def singularity_index(r: NDArray[np.float64]) -> NDArray[np.float64]: ...
def euler_to_r(euler: NDArray[np.float64], camera: bool = False) -> NDArray[np.float64]: ...
def r_to_euler(r: NDArray[np.float64], camera: bool = False) -> NDArray[np.float64]: ...
def cam_matrix() -> NDArray[np.float64]: ...
def reward(
    achieved: NDArray[np.float64], reference: NDArray[np.float64], kind: str = "l1", scale: float = 1.0
) -> NDArray[np.float64]: ...
def rmse_per_joint(achieved: NDArray[np.float64], reference: NDArray[np.float64]) -> NDArray[np.float64]: ...
def robot_names() -> list[str]: ...
def robot_file_text(name: str) -> str: ...

# Which registered robot a robot file's text describes: its top-level `robot` key, or (a file
# written before that key) "delta" when its [geometry] has forearm_length, else "agile_eye".
# InvalidValueError naming `robot` for text that is not TOML or a key naming no robot.
def robot_file_kind(text: str) -> str: ...

class RobotSimBatch:
    """Episodes of any registered robot (see masac.robots.make_batch)."""

    def __init__(
        self,
        robot: str = "delta",
        num_envs: int = 1,
        control_mode: str = "torque",
        reference: str = "random",
        seed: int = 0,
        num_threads: int = 1,
        perturb: str | None = None,
        closure_threshold: float | None = None,
        randomize: str | None = None,
        bed: bool = False,
        physics_dt: float | None = None,
        control_period: float | None = None,
        substeps: int | None = None,
        pgs_iterations: int | None = None,
        projection: bool | None = None,
    ) -> None: ...
    def reset(
        self,
        seed: int | None = None,
        seeds: list[int] | None = None,
        env_ids: list[int] | None = None,
        theta: NDArray[np.float64] | None = None,
        thetadot: NDArray[np.float64] | None = None,
        reference: NDArray[np.float64] | None = None,
    ) -> None: ...
    def step(self, command: NDArray[np.float64]) -> None: ...
    def rollout(self, commands: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    def bed_signal(self, env: int, times: list[float]) -> NDArray[np.float64]: ...
    def reference_window(self, offsets: list[int], clean: bool = False) -> NDArray[np.float64]: ...
    def tracking_rmse(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]: ...
    def mass_matrix(self, theta: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def bias(
        self,
        theta: NDArray[np.float64],
        thetadot: NDArray[np.float64],
        bed: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]: ...
    def gravity_torque(
        self, theta: NDArray[np.float64], bed: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]: ...
    def inverse_dynamics(
        self,
        theta: NDArray[np.float64],
        thetadot: NDArray[np.float64],
        thetaddot: NDArray[np.float64],
        bed: NDArray[np.float64] | None = None,
    ) -> NDArray[np.float64]: ...
    def ik(self, pose: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def fk(self, theta: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def jacobian(self, theta: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def singularity_measure(self, theta: NDArray[np.float64]) -> NDArray[np.float64]: ...
    def body_poses(self) -> NDArray[np.float64]: ...
    def perturbations(self) -> tuple[list[str], NDArray[np.float64]]: ...
    body_names: list[str]
    body_shapes: list[tuple[str, list[dict[str, Any]]]]
    robot_name: str
    robot_toml: str
    simulated_robot_toml: str
    num_envs: int
    dof: int
    limbs: list[tuple[str, list[int]]]
    task_space: str
    pose_unit: str
    closure_unit: str
    reference: str
    reference_names: list[str]
    model_error_presets: list[str]
    randomization_presets: list[str]
    randomized: bool
    bed: bool
    has_bed: bool
    bed_angles: NDArray[np.float64]
    bed_rates: NDArray[np.float64]
    control_mode: str
    physics_dt: float
    control_period: float
    steps_per_control: int
    substeps: int
    projection: bool
    kinetic_energy: NDArray[np.float64]
    episode_steps: int
    closure_threshold: float
    limits: dict[str, Any]
    theta: NDArray[np.float64]
    thetadot: NDArray[np.float64]
    measured_theta: NDArray[np.float64]
    measured_thetadot: NDArray[np.float64]
    motor_torque: NDArray[np.float64]
    pose: NDArray[np.float64]
    reference_pose: NDArray[np.float64]
    pose_error: NDArray[np.float64]
    time: NDArray[np.float64]
    closure_error: NDArray[np.float64]
    max_drift: NDArray[np.float64]
    failed: list[bool]
    failure_reasons: list[str]
    beyond_position_limit: list[bool]

class EABuffer:
    """The Experience-Assembling replay buffer (see masac.buffer.EABuffer)."""

    def __init__(
        self,
        capacity: int,
        num_agents: int,
        obs_dim: int,
        ref_dim: int,
        dyn_dim: int,
        act_dim: int,
        *,
        enabled: bool = True,
        tolerance: float = 0.01,
        norm: str = "l2",
        match_mode: str = "joint",
        matches_per_trajectory: int = 4,
        max_segment_len: int | None = None,
        min_segment_len: int = 1,
        max_assembled_share: float = 0.5,
        batch_assembled_fraction: float | None = None,
        reward: str = "l1",
        reward_scale: float = 1.0,
        seed: int = 0,
        layout: str = "columns",
        achieved_dim: int | None = None,
    ) -> None: ...
    def add(
        self,
        obs: NDArray[np.float64],
        achieved: NDArray[np.float64],
        reference: NDArray[np.float64],
        dyn_state: NDArray[np.float64],
        action: NDArray[np.float64],
        reward: NDArray[np.float64] | None,
        next_obs: NDArray[np.float64],
        next_achieved: NDArray[np.float64],
        next_reference: NDArray[np.float64],
        next_dyn_state: NDArray[np.float64],
        terminated: NDArray[np.bool_],
        truncated: NDArray[np.bool_],
        episode: NDArray[np.int64],
        step: NDArray[np.int64],
    ) -> int: ...
    def end_episode(self, episodes: list[int]) -> None: ...
    def assemble(self) -> dict[str, int | float]: ...
    def start_assembler(self, interval: float = 0.01) -> None: ...
    def stop_assembler(self) -> bool: ...
    def sample(
        self,
        batch_size: int,
        assembled_fraction: float | None = None,
        replace: bool = True,
        keys: list[str] | None = None,
    ) -> dict[str, NDArray[Any]]: ...
    def sample_into(
        self,
        out: dict[str, NDArray[Any]],
        assembled_fraction: float | None = None,
        replace: bool = True,
    ) -> int: ...
    def find_matches(
        self, achieved: NDArray[np.float64], agent: int | None = None
    ) -> dict[str, NDArray[Any]]: ...
    def __len__(self) -> int: ...
    def stats(self) -> dict[str, Any]: ...
    def config(self) -> dict[str, Any]: ...
    def save(self, path: str | os.PathLike[str]) -> None: ...
    @staticmethod
    def load(path: str | os.PathLike[str]) -> EABuffer: ...
    def check_index(self) -> None: ...

# The learners' fused network passes and native update (crates/ensemble_mlp).
def ensemble_mlp_kernel(operands: str = "bf16") -> str: ...
def ensemble_mlp_kernels(operands: str = "bf16") -> list[str]: ...

class EnsembleMlpWorkspace:
    def __init__(
        self,
        members: int,
        batch: int,
        dims: list[int],
        kernel: str | None = None,
        layer_norm: bool = False,
        operands: str = "bf16",
    ) -> None: ...
    @property
    def kernel(self) -> str: ...
    @property
    def operands(self) -> str: ...
    @property
    def shape(self) -> tuple[int, int, list[int]]: ...
    def forward(
        self,
        x: NDArray[np.float32],
        weights: list[NDArray[np.float32]],
        biases: list[NDArray[np.float32]],
        out: NDArray[np.float32],
        inputs: int,
        param_grad: bool,
        input_grad: bool,
    ) -> None: ...
    def backward(
        self,
        d_out: NDArray[np.float32],
        grad_x: NDArray[np.float32] | None = None,
        grad_weights: list[NDArray[np.float32]] | None = None,
        grad_biases: list[NDArray[np.float32]] | None = None,
    ) -> None: ...

_AdamArrays = tuple[list[NDArray[np.float32]], list[NDArray[np.float32]], list[NDArray[np.float32]]]

class SacUpdate:
    def __init__(
        self,
        agents: int,
        obs: int,
        act: int,
        batch: int,
        actor_hidden: list[int],
        critic_hidden: list[int],
        prior: NDArray[np.float32] | None,
        actor: list[NDArray[np.float32]],
        critic: list[NDArray[np.float32]],
        target: list[NDArray[np.float32]],
        log_alpha: NDArray[np.float32],
        actor_adam: _AdamArrays,
        critic_adam: _AdamArrays,
        alpha_adam: _AdamArrays,
        lr: float,
        betas: tuple[float, float],
        eps: float,
        tau: float,
        target_entropy: float,
        autotune_alpha: bool,
        critic_layer_norm: bool = False,
        kernel: str | None = None,
        threads: int = 1,
        operands: str = "bf16",
    ) -> None: ...
    @property
    def kernel(self) -> str: ...
    @property
    def operands(self) -> str: ...
    @property
    def threads(self) -> int: ...
    def times(self) -> dict[str, float]: ...
    def step(
        self,
        inputs: NDArray[np.float32],
        action: NDArray[np.float32],
        reward: NDArray[np.float32],
        discount: NDArray[np.float32],
        noise: NDArray[np.float32],
    ) -> tuple[float, float, float, float]: ...
