"""What ``masac sweep`` and ``masac reproduce --ray`` share: the options of the Ray they run
their trials on, and how a run on Ray ends (Ctrl-C, a Ray that refuses an option)."""

from __future__ import annotations

import argparse
import sys

from masac.cli.arguments import UsageError, count

#: the Ray options of ``masac sweep`` and ``masac reproduce --ray`` (:func:`add_ray_options`),
#: by the keyword of :func:`masac.workflow.sweep.run_trials` each sets
RAY_OPTIONS = {"--address": "address", "--cpus-per-trial": "cpus_per_trial", "--num-cpus": "num_cpus"}


def add_ray_options(p, storage: str) -> None:
    """:data:`RAY_OPTIONS`; ``storage``: the option that names where the trials write (on a
    cluster: shared storage)."""
    from masac.workflow.sweep import CPUS_PER_TRIAL

    p.add_argument(
        "--address",
        default=None,
        help=f"a Ray cluster to run on ('auto': the one this machine belongs to; {storage} must "
        "then be on storage every node sees); default: a local Ray started for this command",
    )
    p.add_argument(
        "--cpus-per-trial",
        type=count,
        default=None,
        help=f"CPUs (and torch threads) of each trial (default {CPUS_PER_TRIAL})",
    )
    p.add_argument(
        "--num-cpus",
        type=count,
        default=None,
        help="CPUs of the local Ray (default: all of this machine)",
    )


def ray_settings(args: argparse.Namespace) -> dict:
    """The :data:`RAY_OPTIONS` given in ``args``, as keywords of
    :func:`masac.workflow.sweep.run_trials` (those not given keep its defaults)."""
    from masac.workflow.sweep import ray_address_problem

    values = {k: getattr(args, k) for k in RAY_OPTIONS.values()}
    if values["address"] is not None and (problem := ray_address_problem(values["address"])):
        raise UsageError("--address", problem)
    return {k: v for k, v in values.items() if v is not None}


def on_ray(work, command: str, how_to_resume: str):
    """Runs ``work()``, which runs Ray Tune trials (on a Ray this process starts, without usage
    reports, unless told otherwise); Ctrl-C ends ``command`` with one line saying how to go
    on, exit 130."""
    import os

    from masac.errors import InvalidValueError

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    try:
        return work()
    except KeyboardInterrupt:
        print(f"{command}: interrupted; {how_to_resume}", file=sys.stderr)
        raise SystemExit(130) from None
    except InvalidValueError as exc:
        # what run_trials refuses before any trial runs names its keyword: name the option
        keyword, _, rest = str(exc).partition(": ")
        option = {"address": "--address", "resume": "--resume"}.get(keyword)
        if option is None:
            raise
        raise UsageError(option, rest) from None


def distinct_trials(args: argparse.Namespace) -> None:
    """Every trial needs a run folder of its own: no learner or seed twice."""
    for option in ("--algos", "--seeds"):
        values = getattr(args, option[2:]) or []
        twice = sorted({str(v) for v in values if values.count(v) > 1})
        if twice:
            raise UsageError(
                option, f"{', '.join(twice)} given twice: each trial needs a run folder of its own"
            )
