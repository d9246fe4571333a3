"""Moved to :mod:`masac.robots.agile_eye.sim` (the Agile Eye's batched simulator,
:class:`~masac.robots.agile_eye.sim.AgileEyeSim`); this name is kept for existing code.

Every name of the moved module that code imports (its ``__all__``, the other helpers, and the
private ones of older code) is the very same object here, so ``isinstance``, pickles (they name
the new module) and ``is`` comparisons agree whichever name code uses. Patch the moved module,
not this one, to change what the package's own code sees. ``python -m masac.sim --plot out.png``
still draws its trajectory.
"""

from masac.robots.agile_eye.sim import (  # noqa: F401  (re-exported for existing code)
    PERTURBATION_PRESETS,
    ROBOT_FILE,
    AgileEyeSim,
    _options_text,
    _seed_u64,
    default_robot_toml,
    load_robot,
    main,
    plot_trajectory,
    reset_targets,
    robot_toml_text,
)

__all__ = ["AgileEyeSim", "robot_toml_text", "default_robot_toml", "PERTURBATION_PRESETS"]

if __name__ == "__main__":
    raise SystemExit(main())
