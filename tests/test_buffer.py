"""masac.buffer: the Experience-Assembling replay buffer through the Python API."""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest
from masac import _native, errors
from masac.buffer import EXTRA_SAMPLE_KEYS, SAMPLE_KEYS, EABuffer, EAConfig

N, OBS, REF, DYN, ACT = 3, 2, 1, 6, 1


LAYOUT = ["columns"]


@pytest.fixture(params=["columns", "rows"], autouse=True)
def layout(request):
    """Every test runs on both storage layouts."""
    LAYOUT[0] = request.param
    yield request.param
    LAYOUT[0] = "columns"


def make(capacity=1000, ea=True, seed=0, n=N, ref=REF):
    return EABuffer(
        capacity,
        num_agents=n,
        obs_dim=OBS,
        ref_dim=ref,
        dyn_dim=DYN,
        act_dim=ACT,
        ea=ea,
        seed=seed,
        layout=LAYOUT[0],
    )


def batch(b, ep=0, step0=0, rng=None, n=N, ref=REF, reward=True):
    """A batch of b transitions whose fields are random but whose obs[..., 0, 0] encodes the
    step (so rows can be identified after sampling)."""
    rng = rng or np.random.default_rng(ep)

    def f(*s):
        return rng.uniform(-1, 1, (b, *s))

    d = dict(
        obs=f(n, OBS),
        achieved=f(n, ref),
        ref=f(n, ref),
        dyn=f(DYN),
        action=f(n, ACT),
        next_obs=f(n, OBS),
        next_achieved=f(n, ref),
        next_ref=f(n, ref),
        next_dyn=f(DYN),
        terminated=np.zeros(b, bool),
        truncated=np.zeros(b, bool),
        episode=np.full(b, ep),
        step=np.arange(step0, step0 + b),
    )
    d["obs"][:, 0, 0] = d["step"]
    d["reward"] = (-np.abs(d["next_achieved"] - d["next_ref"]).sum(-1)) if reward else None
    return d


def test_defaults_and_config():
    cfg = EAConfig()
    assert (cfg.enabled, cfg.tolerance, cfg.norm, cfg.match_mode) == (True, 0.01, "l2", "joint")
    assert (cfg.matches_per_trajectory, cfg.max_segment_len, cfg.min_segment_len) == (4, None, 1)
    assert (cfg.max_assembled_share, cfg.batch_assembled_fraction) == (0.5, None)
    assert (cfg.reward, cfg.reward_scale) == ("l1", 1.0)
    buf = make(1000)
    c = buf.config
    assert (c["capacity"], c["num_agents"], c["obs_dim"], c["ref_dim"], c["dyn_dim"], c["act_dim"]) == (
        1000,
        N,
        OBS,
        REF,
        DYN,
        ACT,
    )
    s = buf.stats()
    assert (s["capacity_real"], s["capacity_assembled"], s["rows"]) == (500, 500, 0)
    assert make(1000, ea=False).stats()["capacity_real"] == 1000
    assert len(buf) == 0 and "EABuffer(capacity=1000" in repr(buf)


@pytest.mark.parametrize(
    "kw",
    [
        dict(tolerance=0.0),
        dict(norm="huber"),
        dict(match_mode="x"),
        dict(max_assembled_share=1.0),
        dict(reward="l3"),
        dict(reward_scale=-1.0),
        dict(min_segment_len=0),
    ],
)
def test_bad_config(kw):
    with pytest.raises(errors.InvalidValueError):
        make(100, ea=EAConfig(**kw))


def test_bad_layout():
    with pytest.raises(errors.InvalidValueError, match="layout"):
        EABuffer(10, 3, 2, 1, 6, 1, layout="diagonal")


def test_add_single_and_batch_and_sample_shapes():
    buf = make(1000, ea=False)
    d = batch(1)
    one = {k: (v[0] if v is not None else None) for k, v in d.items()}
    assert buf.add(**one) == 0
    assert buf.add(**batch(99, step0=1)) == 1
    assert len(buf) == 100
    s = buf.sample(256)
    assert tuple(s) == SAMPLE_KEYS
    shapes = dict(
        obs=(256, N, OBS),
        achieved=(256, N, REF),
        ref=(256, N, REF),
        dyn=(256, DYN),
        action=(256, N, ACT),
        reward=(256, N),
        next_obs=(256, N, OBS),
        next_achieved=(256, N, REF),
        next_ref=(256, N, REF),
        next_dyn=(256, DYN),
        terminated=(256,),
        truncated=(256,),
        episode=(256,),
        step=(256,),
        assembled=(256,),
    )
    for k, shp in shapes.items():
        assert s[k].shape == shp, k
        assert s[k].flags.owndata and s[k].flags.writeable and s[k].flags.c_contiguous
    for k in ("obs", "dyn", "reward", "next_ref"):
        assert s[k].dtype == np.float32
    assert s["terminated"].dtype == np.bool_ and s["episode"].dtype == np.int64
    # rows are whole: the step in obs matches the step column
    np.testing.assert_array_equal(s["obs"][:, 0, 0], s["step"].astype(np.float32))
    # fresh arrays: two samples never share memory
    s2 = buf.sample(256)
    assert not np.shares_memory(s["obs"], s2["obs"])
    extra = buf.sample(8, keys=["obs", *EXTRA_SAMPLE_KEYS])
    assert tuple(extra) == ("obs", *EXTRA_SAMPLE_KEYS)
    assert extra["relabelled"].shape == (8, N) and not extra["relabelled"].any()
    np.testing.assert_array_equal(extra["ref_episode"], 0)


def test_reward_none_is_the_task_reward():
    buf = make(100, ea=EAConfig(reward="l2", reward_scale=3.0))
    d = batch(20, reward=False)
    buf.add(**d)
    s = buf.sample(20, replace=False, keys=["step", "reward"])
    want = _native.reward(d["next_achieved"], d["next_ref"], "l2", 3.0).astype(np.float32)
    np.testing.assert_array_equal(s["reward"], want[s["step"]])


def test_bad_input_raises_typed_errors_and_stores_nothing():
    buf = make(100)
    good = batch(5)
    for field, bad, exc, msg in [
        ("obs", np.zeros((5, N, OBS + 1)), errors.ShapeError, f"obs: expected shape (5, {N}, {OBS})"),
        ("next_ref", np.zeros((5, N)), errors.ShapeError, "next_ref: expected shape (5, 3, 1)"),
        ("dyn", np.zeros((4, DYN)), errors.ShapeError, "dyn: expected shape (5, 6)"),
        ("reward", np.zeros((5, N, 1)), errors.ShapeError, "reward: expected shape (5, 3)"),
        ("episode", np.zeros(4, int), errors.ShapeError, "episode"),
        ("action", np.array([["a"]] * 5), errors.DTypeError, "action"),
        ("terminated", np.zeros(5, float), errors.DTypeError, "terminated"),
        ("step", np.zeros(5, float), errors.DTypeError, "step"),
        ("episode", -np.ones(5, int), errors.InvalidValueError, "episode"),
    ]:
        d = dict(good, **{field: bad})
        with pytest.raises(exc, match=msg.replace("(", r"\(").replace(")", r"\)")):
            buf.add(**d)
    d = dict(good)
    d["next_obs"] = good["next_obs"].copy()
    d["next_obs"][4, 2, 1] = np.nan
    with pytest.raises(errors.NonFiniteError, match="next_obs.*row 4"):
        buf.add(**d)
    d = dict(good, obs=good["obs"] * 1e300)
    with pytest.raises(errors.NonFiniteError, match="obs"):
        buf.add(**d)
    with pytest.raises(errors.ShapeError, match="obs"):
        buf.add(**dict(good, obs=np.zeros(3)))
    assert len(buf) == 0 and buf.stats()["rows_added_total"] == 0
    buf.add(**good)
    assert len(buf) == 5


def test_empty_and_without_replacement():
    buf = make(100, ea=False)
    with pytest.raises(errors.EmptyBufferError):
        buf.sample(1)
    assert issubclass(errors.EmptyBufferError, errors.BufferError)
    buf.add(**batch(10))
    s = buf.sample(10, replace=False)
    assert sorted(s["step"].tolist()) == list(range(10))
    with pytest.raises(errors.EmptyBufferError, match="11 rows"):
        buf.sample(11, replace=False)
    with pytest.raises(errors.InvalidValueError):
        buf.sample(4, assembled_fraction=2.0)


def test_ring_overwrites_oldest():
    buf = make(10, ea=False)
    for i in range(25):
        d = batch(1, step0=i)
        buf.add(**{k: (v[0] if v is not None else None) for k, v in d.items()})
    assert len(buf) == 10
    s = buf.sample(10, replace=False)
    assert sorted(s["step"].tolist()) == list(range(15, 25))


def test_same_seed_same_samples():
    a, b = make(100, seed=5), make(100, seed=5)
    d = batch(50)
    a.add(**d)
    b.add(**d)
    np.testing.assert_array_equal(a.sample(64)["step"], b.sample(64)["step"])
    c = make(100, seed=6)
    c.add(**d)
    assert not np.array_equal(a.sample(64)["step"], c.sample(64)["step"])


def hand_built(buf):
    """Episode 1 achieves 0.1(u+1) * (1, -1, 1); episode 2's references hit it at step 2."""

    def rows(ep, ach, refs, trunc_last):
        T = len(ach) - 1
        d = dict(
            obs=np.zeros((T, N, OBS)),
            dyn=np.zeros((T, DYN)),
            action=np.zeros((T, N, ACT)),
            next_obs=np.zeros((T, N, OBS)),
            next_dyn=np.zeros((T, DYN)),
            achieved=ach[:-1],
            next_achieved=ach[1:],
            ref=refs[:-1],
            next_ref=refs[1:],
            reward=None,
            terminated=np.zeros(T, bool),
            truncated=np.arange(T) == T - 1 if trunc_last else np.zeros(T, bool),
            episode=np.full(T, ep),
            step=np.arange(T),
        )
        d["obs"][:, :, 0] = np.arange(T)[:, None]
        buf.add(**d)

    sign = np.array([1.0, -1.0, 1.0])[:, None]
    ach1 = np.array([0.1 * u * sign for u in range(6)])  # (6, 3, 1)
    ref1 = np.full((6, N, 1), 5.0)
    rows(1, ach1, ref1, False)
    ref2 = np.array([[1.5] * 3, [2.0] * 3, [0.25, -0.3, 0.2], [0.4, -0.4, 0.4], [3.0] * 3])
    ach2 = np.full((5, N, 1), 10.0)
    rows(2, ach2, ref2[..., None], True)


def test_hand_built_assembly():
    buf = make(100, ea=EAConfig(tolerance=0.01, matches_per_trajectory=4), seed=1)
    hand_built(buf)
    rep = buf.assemble()
    assert (rep["episodes"], rep["matches"]) == (1, 0)  # episode 2 ended (truncated), no match
    buf.end_episode(1)
    rep = buf.assemble()
    assert (rep["episodes"], rep["matches"], rep["rows_assembled"]) == (1, 1, 3)
    s = buf.stats()
    assert (s["rows_real"], s["rows_assembled"], s["matches_found"]) == (9, 3, 1)
    assert s["assembly_seconds"] >= 0 and s["assembly_passes"] == 2
    a = buf.sample(
        3,
        assembled_fraction=1.0,
        replace=False,
        keys=[
            "step",
            "ref_step",
            "ref_episode",
            "ref",
            "next_ref",
            "reward",
            "relabelled",
            "assembled",
            "obs",
        ],
    )
    o = np.argsort(a["step"])
    np.testing.assert_array_equal(a["step"][o], [1, 2, 3])
    np.testing.assert_array_equal(a["ref_step"][o], [0, 1, 2])
    assert (a["ref_episode"] == 2).all() and a["assembled"].all() and a["relabelled"].all()
    np.testing.assert_array_equal(a["obs"][o, 0, 0], [1, 2, 3])
    np.testing.assert_array_equal(a["next_ref"][o][-1, :, 0], np.float32([0.4, -0.4, 0.4]))
    # rewards recomputed with the task's reward: -|next_achieved - next_ref|, exactly
    ach = np.array([0.1 * u * np.array([1.0, -1.0, 1.0]) for u in (2, 3, 4)])
    nref = np.array([[2.0] * 3, [0.25, -0.3, 0.2], [0.4, -0.4, 0.4]])
    want = _native.reward(ach[..., None], nref[..., None]).astype(np.float32)
    np.testing.assert_array_equal(a["reward"][o], want)
    np.testing.assert_array_equal(a["reward"][o][-1], 0.0)
    buf.check_index()


def test_assembled_fraction_and_background_assembler():
    buf = make(100, ea=EAConfig(tolerance=0.01), seed=1)
    buf.start_assembler(0.005)
    with pytest.raises(errors.BufferError):
        buf.start_assembler()
    hand_built(buf)
    buf.end_episode([1])
    import time

    t0 = time.time()
    while buf.stats()["rows_assembled"] < 3 and time.time() - t0 < 10:
        time.sleep(0.002)
    assert buf.stats()["assembler_running"]
    assert buf.stop_assembler() is True and buf.stop_assembler() is False
    s = buf.sample(40, assembled_fraction=0.25)
    assert s["assembled"].sum() == 10
    s = buf.sample(12, replace=False)
    assert s["assembled"].sum() == 3


def test_sample_into_caller_arrays():
    buf = make(100, ea=False)
    buf.add(**batch(30))
    out = {
        "obs": np.zeros((16, N, OBS), np.float32),
        "step": np.zeros(16, np.int64),
        "terminated": np.ones(16, bool),
    }
    r = buf.sample(16, out=out)
    assert r is out
    np.testing.assert_array_equal(out["obs"][:, 0, 0], out["step"])
    assert not out["terminated"].any()
    with pytest.raises(errors.ShapeError, match="obs"):
        buf.sample(16, out={"obs": np.zeros((16, N, OBS), np.float64)})
    with pytest.raises(errors.ShapeError):
        buf.sample(16, out={"obs": np.zeros((16, N, OBS), np.float32), "step": np.zeros(8, np.int64)})
    with pytest.raises(errors.InvalidValueError):
        buf.sample(16, out={"nope": np.zeros(16, np.float32)})


def contents(buf):
    s = buf.sample(len(buf), replace=False, keys=list(SAMPLE_KEYS + EXTRA_SAMPLE_KEYS))
    o = np.lexsort((s["ref_step"], s["step"], s["episode"], s["assembled"]))
    return {k: v[o] for k, v in s.items()}


def test_save_load_round_trip(tmp_path):
    buf = make(100, ea=EAConfig(tolerance=0.01, max_segment_len=2), seed=3)
    hand_built(buf)
    buf.add(**batch(20, ep=7))
    buf.end_episode([1])
    buf.assemble()
    p = tmp_path / "buf.eab"
    buf.save(p)
    assert [f.name for f in tmp_path.iterdir()] == ["buf.eab"], "no temporary file left"
    back = EABuffer.load(p)
    assert back.config == buf.config and back.ea == buf.ea and back.layout == buf.layout
    assert back.stats()["matches_found"] == buf.stats()["matches_found"]
    a, b = contents(buf), contents(back)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    # the sampling position is restored too: the next draws agree
    np.testing.assert_array_equal(buf.sample(32)["step"], back.sample(32)["step"])
    back.check_index()
    # and the loaded buffer keeps working: the ended episode is not assembled again
    assert back.assemble()["rows_assembled"] == 0
    back.add(**batch(5, ep=8))
    assert len(back) == len(buf) + 5


def test_corrupted_files_are_rejected(tmp_path):
    buf = make(50, seed=3)
    buf.add(**batch(30))
    p = tmp_path / "b.eab"
    buf.save(p)
    raw = p.read_bytes()
    for name, data, msg in [
        ("flip", raw[:100] + bytes([raw[100] ^ 1]) + raw[101:], "checksum"),
        ("trunc", raw[:-7], "truncated"),
        ("trunc_half", raw[: len(raw) // 2], "truncated"),
        ("foreign", b"PK\x03\x04" + raw[4:], "not a masac"),
        ("empty", b"", "not a masac"),
    ]:
        q = tmp_path / name
        q.write_bytes(data)
        with pytest.raises(errors.CorruptFileError, match=msg):
            EABuffer.load(q)
    with pytest.raises(errors.MasacIOError):
        EABuffer.load(tmp_path / "missing.eab")


def test_failed_save_leaves_the_previous_file(tmp_path):
    buf = make(50, ea=False, seed=3)
    buf.add(**batch(30))
    p = tmp_path / "b.eab"
    buf.save(p)
    before = p.read_bytes()
    # saving into a path that is a directory fails; the old file and the directory are intact
    d = tmp_path / "dir"
    d.mkdir()
    with pytest.raises(errors.MasacIOError):
        buf.save(d)
    assert p.read_bytes() == before
    assert sorted(f.name for f in tmp_path.iterdir()) == ["b.eab", "dir"]
    buf.add(**batch(5, ep=1))
    buf.save(p)
    assert len(EABuffer.load(p)) == 35


def test_python_threads_add_and_sample_concurrently():
    buf = make(2000, ea=EAConfig(tolerance=0.05), seed=0)
    buf.start_assembler(0.002)
    stop = threading.Event()
    bad = []

    def writer(w):
        rng = np.random.default_rng(w)
        for e in range(20):
            d = batch(25, ep=w * 1000 + e, rng=rng)
            d["truncated"][-1] = True
            buf.add(**d)

    def sampler():
        while not stop.is_set():
            if len(buf) == 0:
                continue
            s = buf.sample(64, keys=["obs", "step"])
            if not np.array_equal(s["obs"][:, 0, 0], s["step"].astype(np.float32)):
                bad.append(s)

    ws = [threading.Thread(target=writer, args=(w,)) for w in range(4)]
    ss = [threading.Thread(target=sampler) for _ in range(2)]
    for t in ws + ss:
        t.start()
    for t in ws:
        t.join()
    stop.set()
    for t in ss:
        t.join()
    buf.stop_assembler()
    assert not bad
    assert buf.stats()["rows_added_total"] == 4 * 20 * 25
    buf.assemble()
    buf.check_index()


@pytest.mark.parametrize("norm", ["l1", "l2", "linf"])
def test_find_matches_equals_brute_force(norm):
    rng = np.random.default_rng(1)
    buf = make(8000, ea=EAConfig(tolerance=0.05, norm=norm), seed=0)
    refs = np.round(rng.uniform(-1, 1, (4000, N, 1)) * 8) / 8  # a lattice: ties and exact hits
    d = batch(4000)
    d["next_ref"] = refs
    d["episode"] = np.arange(4000) // 100
    d["step"] = np.arange(4000) % 100
    buf.add(**d)
    q = refs[rng.integers(0, 4000, 300)] + rng.uniform(-0.04, 0.04, (300, N, 1))
    q[::3] = rng.uniform(-1, 1, (100, N, 1))
    got = buf.find_matches(q)
    flat = refs.reshape(4000, -1)
    for i in range(300):
        diff = flat - q[i].reshape(-1)
        dist = {"l1": np.abs(diff).sum(1), "l2": np.sqrt((diff**2).sum(1)), "linf": np.abs(diff).max(1)}[norm]
        ok = np.flatnonzero(dist <= 0.05)
        assert got["found"][i] == (len(ok) > 0)
        if len(ok):
            best = min(ok, key=lambda j: (dist[j], d["episode"][j], d["step"][j]))
            assert (got["episode"][i], got["step"][i]) == (d["episode"][best], d["step"][best])
            assert got["distance"][i] == pytest.approx(dist[best], abs=1e-12)
    with pytest.raises(errors.ShapeError):
        buf.find_matches(np.zeros((3, N)))
    with pytest.raises(errors.BufferError):
        make(100, ea=False).find_matches(q)


def test_crash_during_save_leaves_the_previous_file(tmp_path, layout):
    """A process killed (SIGKILL) while save() writes its temporary file leaves the previous
    file intact and loadable."""
    import signal
    import subprocess
    import sys
    import time

    p = tmp_path / "b.eab"
    small = make(100, ea=False)
    small.add(**batch(7))
    small.save(p)
    before = p.read_bytes()
    script = f"""
import numpy as np
from masac.buffer import EABuffer
b = EABuffer(400_000, 3, 2, 1, 6, 1, ea=False)
d = {{k: np.zeros((100_000, *s)) for k, s in dict(obs=(3, 2), achieved=(3, 1), ref=(3, 1), dyn=(6,),
      action=(3, 1), next_obs=(3, 2), next_achieved=(3, 1), next_ref=(3, 1), next_dyn=(6,)).items()}}
for i in range(4):
    b.add(reward=None, terminated=np.zeros(100_000, bool), truncated=np.zeros(100_000, bool),
          episode=np.full(100_000, i), step=np.arange(100_000), **d)
print("ready", flush=True)
b.save({str(p)!r})
print("saved", flush=True)
"""
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    killed_mid_write = False
    try:
        assert proc.stdout.readline().strip() == "ready"
        t0 = time.time()
        while time.time() - t0 < 20 and proc.poll() is None:
            if any(f.name.startswith(".b.eab.tmp-") for f in tmp_path.iterdir()):
                proc.send_signal(signal.SIGKILL)
                killed_mid_write = True
                break
            time.sleep(0.0005)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert killed_mid_write, "the save finished before the test could interrupt it"
    # the target still holds the previous file, whole
    assert p.read_bytes() == before
    assert len(EABuffer.load(p)) == 7
    # what the killed save leaves is only its temporary file, which load never sees
    assert {f.name for f in tmp_path.iterdir()} - {"b.eab"} <= {
        f.name for f in tmp_path.iterdir() if f.name.startswith(".b.eab.tmp-")
    }


def test_absurd_batch_size_is_refused():
    buf = make(100, ea=False)
    buf.add(**batch(10))
    with pytest.raises(errors.InvalidValueError, match="batch_size"):
        buf.sample(1 << 40)
    with pytest.raises(errors.InvalidValueError):
        buf.sample(-1)


# -- references with a preview: achieved_dim < ref_dim -------------------------------------------
def make_preview(capacity=200, ea=True, seed=0, achieved_dim=1, ref=3):
    return EABuffer(capacity, N, OBS, ref, DYN, ACT, ea, seed, achieved_dim=achieved_dim, layout=LAYOUT[0])


def preview_batch(b, ep=0, rng=None, ach=1, ref=3):
    d = batch(b, ep=ep, rng=rng, ref=ref, reward=False)
    rng = rng or np.random.default_rng(ep + 100)
    d["achieved"] = rng.uniform(-1, 1, (b, N, ach))
    d["next_achieved"] = rng.uniform(-1, 1, (b, N, ach))
    return d


def test_achieved_dim_keyword_shapes_and_rewards():
    assert make(100).config["achieved_dim"] == REF  # default: ref_dim
    assert make(100).achieved_dim == REF
    buf = make_preview(200, ea=EAConfig(reward="l2", reward_scale=2.0))
    c = buf.config
    assert (c["ref_dim"], c["achieved_dim"]) == (3, 1)
    assert buf.achieved_dim == 1 and buf.stats()["achieved_dim"] == 1
    assert "achieved_dim=1" in repr(buf)
    d = preview_batch(40)
    buf.add(**d)
    s = buf.sample(64)
    for k, shp in dict(
        achieved=(64, N, 1),
        next_achieved=(64, N, 1),
        ref=(64, N, 3),
        next_ref=(64, N, 3),
        obs=(64, N, OBS),
        reward=(64, N),
    ).items():
        assert s[k].shape == shp, k
    # reward=None: the task's reward of next_achieved against the first component of next_ref
    target = np.ascontiguousarray(d["next_ref"][..., :1])
    want = _native.reward(d["next_achieved"], target, "l2", 2.0).astype(np.float32)
    np.testing.assert_array_equal(s["reward"], want[s["step"]])
    np.testing.assert_array_equal(s["next_ref"], d["next_ref"][s["step"]].astype(np.float32))
    # achieved has achieved_dim values per agent, ref has ref_dim
    with pytest.raises(errors.ShapeError, match=r"achieved: expected shape \(40, 3, 1\)"):
        buf.add(**dict(d, achieved=np.zeros((40, N, 3))))
    with pytest.raises(errors.ShapeError, match=r"next_ref: expected shape \(40, 3, 3\)"):
        buf.add(**dict(d, next_ref=np.zeros((40, N, 1))))
    # queries have achieved_dim values per agent
    assert buf.find_matches(np.zeros((2, N, 1)))["found"].shape == (2,)
    with pytest.raises(errors.ShapeError):
        buf.find_matches(np.zeros((2, N, 3)))


@pytest.mark.parametrize("bad", [0, 4, 10])
def test_achieved_dim_is_validated(bad):
    with pytest.raises(errors.InvalidValueError, match="achieved_dim"):
        make_preview(100, achieved_dim=bad)
    with pytest.raises(errors.InvalidValueError, match="achieved_dim"):
        make_preview(100, achieved_dim=bad, ea=False)


def test_achieved_dim_rejects_non_integers_and_bounds_the_matching_key():
    with pytest.raises(errors.InvalidValueError, match="achieved_dim"):
        make_preview(100, achieved_dim=1.0)
    with pytest.raises(errors.InvalidValueError, match="achieved_dim"):
        make_preview(100, achieved_dim=-1)
    # the joint key is num_agents x achieved_dim (at most 8): 3 x 3 is refused, 3 x 2 is fine
    with pytest.raises(errors.InvalidValueError, match="achieved_dim"):
        make_preview(100, achieved_dim=3, ref=4)
    make_preview(100, achieved_dim=2, ref=9)
    make_preview(100, achieved_dim=3, ref=4, ea=EAConfig(match_mode="per_agent"))


def test_preview_relabelling_keeps_whole_references():
    """A (episode 1) reaches 0.1 (u+1) per agent; B (episode 2) asks for 0.4 after its step 2
    (target, then a preview 7, 8 that A never reaches); a trap C (episode 3) has previews equal
    to A's values and far targets. Only A3 ~ B2 matches; relabelled rows carry B's 3 components."""
    buf = make_preview(200, ea=EAConfig(tolerance=0.01), seed=1)

    def z(*s):
        return np.zeros(s)

    def rows(ep, nach, nref, trunc_last):
        b = len(nach)
        buf.add(
            obs=np.stack([np.full((N, OBS), u) for u in range(b)]),
            achieved=nach - 0.1,
            ref=nref,
            dyn=z(b, DYN),
            action=z(b, N, ACT),
            reward=None,
            next_obs=z(b, N, OBS),
            next_achieved=nach,
            next_ref=nref,
            next_dyn=z(b, DYN),
            terminated=np.zeros(b, bool),
            truncated=np.arange(b) == b - 1 if trunc_last else np.zeros(b, bool),
            episode=np.full(b, ep),
            step=np.arange(b),
        )

    a = np.array([np.full((N, 1), 0.1 * (u + 1)) for u in range(5)])
    ref_a = np.concatenate([a + 5.0, a + 100.0, a + 200.0], axis=-1)
    rows(1, a, ref_a, False)
    tb = np.array([2.0, 2.0, 0.4, 3.0])
    ref_b = np.stack([np.tile([t, 7.0 + u, 8.0 + u], (N, 1)) for u, t in enumerate(tb)])
    rows(2, np.full((4, N, 1), 10.0), ref_b, True)
    ref_c = np.concatenate([a + 70.0, a, a], axis=-1)
    rows(3, np.full((5, N, 1), -50.0), ref_c, True)
    buf.end_episode(1)
    rep = buf.assemble()
    assert (rep["matches"], rep["rows_assembled"]) == (1, 3)
    s = buf.sample(
        3,
        assembled_fraction=1.0,
        replace=False,
        keys=["step", "ref_step", "ref_episode", "ref", "next_ref", "reward", "next_achieved"],
    )
    o = np.argsort(s["step"])
    np.testing.assert_array_equal(s["step"][o], [1, 2, 3])
    np.testing.assert_array_equal(s["ref_step"][o], [0, 1, 2])
    assert (s["ref_episode"] == 2).all()
    np.testing.assert_array_equal(s["next_ref"][o], ref_b[:3].astype(np.float32))
    np.testing.assert_array_equal(s["ref"][o], ref_b[:3].astype(np.float32))
    want = _native.reward(a[1:4], np.ascontiguousarray(ref_b[:3, :, :1])).astype(np.float32)
    np.testing.assert_array_equal(s["reward"][o], want)
    np.testing.assert_array_equal(s["reward"][o][-1], 0.0)
    m = buf.find_matches(np.stack([np.full((N, 1), 0.4), np.full((N, 1), 0.2)]))
    np.testing.assert_array_equal(m["found"], [True, False])  # 0.2 is only a preview of C
    assert (m["episode"][0], m["step"][0]) == (2, 2)
    buf.check_index()


def test_save_load_round_trip_with_achieved_dim(tmp_path):
    buf = make_preview(300, ea=EAConfig(tolerance=0.3, match_mode="per_agent"), seed=5)
    rng = np.random.default_rng(3)
    for ep in range(6):
        d = preview_batch(10, ep=ep, rng=rng)
        d["truncated"][-1] = True
        buf.add(**d)
    buf.assemble()
    assert buf.stats()["rows_assembled"] > 0
    p = tmp_path / "preview.eab"
    buf.save(p)
    back = EABuffer.load(p)
    assert back.config == buf.config and back.achieved_dim == 1 and back.layout == buf.layout
    a, b = contents(buf), contents(back)
    assert a["achieved"].shape[-1] == 1 and a["ref"].shape[-1] == 3
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=k)
    np.testing.assert_array_equal(buf.sample(32)["step"], back.sample(32)["step"])
    back.check_index()


def test_version_1_files_load_with_achieved_dim_equal_to_ref_dim():
    path = os.path.join(
        os.path.dirname(__file__), os.pardir, "crates", "ea_buffer", "tests", "data", "format_v1.eab"
    )
    with open(path, "rb") as f:
        assert int.from_bytes(f.read(12)[8:], "little") == 1
    buf = EABuffer.load(path)
    c = buf.config
    assert (c["num_agents"], c["ref_dim"], c["achieved_dim"], c["layout"]) == (2, 2, 2, "rows")
    s = buf.sample(8, keys=["achieved", "ref"])
    assert s["achieved"].shape == (8, 2, 2) and s["ref"].shape == (8, 2, 2)
    assert buf.stats()["rows_assembled"] > 0
    buf.check_index()
