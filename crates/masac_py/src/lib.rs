//! `masac._native`: the Python bindings of masac's Rust core.
//!
//! One crate wraps the pure crates (the robots behind `parallel_robot`, `ea_buffer`,
//! `ensemble_mlp`, `tracking_task`). Shapes are
//! checked here, values in the core; every error goes through [`errors::enter_native`] or the
//! `From<NativeError> for PyErr` conversion, which raise classes of `masac.errors`.
//!
//! The robots behind the robot interface (`parallel_robot`) are registered in one table,
//! `registry::ROBOTS`, the only place in this crate that names them; `RobotSimBatch`
//! (`robot_sim`) drives any registered robot through the registry's object-safe traits.

mod arrays;
mod buffer;
mod dynamics;
mod ensemble_mlp;
mod errors;
mod kinematics;
mod registry;
mod robot_sim;
mod task;

use pyo3::prelude::*;

#[pymodule]
mod _native {
    #[pymodule_export]
    use super::buffer::PyEABuffer;
    #[pymodule_export]
    use super::dynamics::PyRobotDynamics;
    #[pymodule_export]
    use super::ensemble_mlp::{
        ensemble_mlp_kernel, ensemble_mlp_kernels, PyEnsembleMlp, PySacUpdate,
    };
    #[pymodule_export]
    use super::kinematics::{
        cam_matrix, closure_residual, euler_to_r, fk, ik, jacobian, joint_axes, r_to_euler,
        singularity_index,
    };
    #[pymodule_export]
    use super::robot_sim::{robot_file_kind, robot_file_text, robot_names, PyRobotSimBatch};
    #[pymodule_export]
    use super::task::{reward, rmse_per_joint};

    use pyo3::prelude::*;

    #[pymodule_init]
    fn init(m: &Bound<'_, PyModule>) -> PyResult<()> {
        m.add("__version__", env!("CARGO_PKG_VERSION"))?;
        Ok(())
    }
}
