"""One suite run against every optimiser (PSO, APSO, RAPSO, APF, and RAPSO in 3 sub-swarms)
on functions with known optima, plus the interface contract (batches, budget, bounds, seeds)."""
import numpy as np
import pytest

from swarmcap.swarm import APF, APSO, PSO, RAPSO, MirroredSwarms, SubSwarms, SwarmConfig, make_optimiser

ALGORITHMS = ["pso", "apso", "rapso", "apf"]
VARIANTS = ALGORITHMS + ["rapso-x3"]


def config(variant: str, **kw) -> SwarmConfig:
    if variant == "rapso-x3":
        return SwarmConfig(algorithm="rapso", swarms=3, **kw)
    return SwarmConfig(algorithm=variant, **kw)


def box(dim, half):
    return np.full(dim, -float(half)), np.full(dim, float(half))


def sphere(c):
    return lambda x: np.sum((x - c) ** 2, axis=1)


def rosenbrock(c):
    """Shifted Rosenbrock: minimum 0 at x = c."""
    def f(x):
        z = x - c + 1.0
        return np.sum(100.0 * (z[:, 1:] - z[:, :-1] ** 2) ** 2 + (1.0 - z[:, :-1]) ** 2, axis=1)
    return f


def rastrigin(c):
    def f(x):
        d = x - c
        return 10.0 * d.shape[1] + np.sum(d * d - 10.0 * np.cos(2 * np.pi * d), axis=1)
    return f


class Recorder:
    """Wraps a fitness, recording every batch it is called with."""

    def __init__(self, fn):
        self.fn = fn
        self.batches = []

    def __call__(self, x):
        assert x.ndim == 2 and x.dtype == np.float64
        self.batches.append(np.array(x))
        return self.fn(x)


# -- known optima ---------------------------------------------------------------------
SPHERE_TOL = {"pso": 0.08, "apso": 0.2, "rapso": 0.2, "apf": 1.0, "rapso-x3": 0.25}


@pytest.mark.parametrize("variant", VARIANTS)
def test_shifted_sphere_27d(variant):
    D = 27
    c = np.full(D, 0.6)  # start 3.1 away from the optimum, sigma = 1 per dimension covers it
    lo, hi = box(D, 5)
    opt = make_optimiser(config(variant, particles=60, iterations=150), D, lo, hi)
    start_error = np.linalg.norm(c)
    for seed in (0, 1):
        res = opt.step(sphere(c), np.zeros(D), np.ones(D), np.random.default_rng(seed))
        assert np.linalg.norm(res.best - c) < SPHERE_TOL[variant] < start_error
        assert res.best_fitness == pytest.approx(sphere(c)(res.best[None])[0])


ROSEN_TOL = {"pso": 0.005, "apso": 0.005, "rapso": 0.005, "apf": 0.15, "rapso-x3": 0.005}


@pytest.mark.parametrize("variant", VARIANTS)
def test_shifted_rosenbrock_2d(variant):
    D = 2
    c = np.array([0.7, -0.4])
    lo, hi = box(D, 5)
    opt = make_optimiser(config(variant, particles=50, iterations=100), D, lo, hi)
    f0 = rosenbrock(c)(np.zeros((1, D)))[0]
    for seed in (0, 1, 2):
        res = opt.step(rosenbrock(c), np.zeros(D), np.ones(D), np.random.default_rng(seed))
        assert res.best_fitness < ROSEN_TOL[variant] < f0


@pytest.mark.parametrize("variant", VARIANTS)
def test_rastrigin_2d_global_optimum(variant):
    D = 2
    c = np.array([1.3, -1.3])  # start in another basin; sigma = 2 covers the optimum
    lo, hi = box(D, 5.12)
    opt = make_optimiser(config(variant, particles=60, iterations=100), D, lo, hi)
    for seed in (0, 1, 2):
        res = opt.step(rastrigin(c), np.zeros(D), np.full(D, 2.0), np.random.default_rng(seed))
        assert np.max(np.abs(res.best - c)) < 0.05


@pytest.mark.parametrize("variant", VARIANTS)
def test_tracks_moving_optimum(variant):
    """Frame to frame, as the tracker does: re-diversify around the last estimate."""
    D = 10
    rng = np.random.default_rng(5)
    walk = np.random.default_rng(6)
    c = np.zeros(D)
    est = np.zeros(D)
    lo, hi = box(D, 50)
    opt = make_optimiser(config(variant, particles=100, iterations=15), D, lo, hi)
    errors = []
    for _ in range(25):
        c = c + 0.1 + 0.05 * walk.standard_normal(D)  # drifts 2.5 per dimension in total
        target = c.copy()
        fitness = lambda x: 1.0 - np.exp(-np.sum((x - target) ** 2, axis=1) / 2.0)
        est = opt.step(fitness, est, np.full(D, 0.2), rng).best
        errors.append(np.sqrt(np.mean((est - c) ** 2)))
    assert np.linalg.norm(c) > 7.0
    assert max(errors) < 0.15


# -- contract ---------------------------------------------------------------------------
@pytest.mark.parametrize("variant", VARIANTS)
def test_batches_budget_and_history(variant):
    D, N, K = 5, 30, 7
    cfg = config(variant, particles=N, iterations=K)
    lo, hi = box(D, 3)
    opt = make_optimiser(cfg, D, lo, hi)
    rec = Recorder(sphere(np.full(D, 0.5)))
    res = opt.step(rec, np.zeros(D), np.ones(D), np.random.default_rng(0))
    assert len(rec.batches) == K + 1
    assert all(b.shape == (N, D) for b in rec.batches)
    assert res.evaluations == N * (K + 1) == cfg.evaluations
    assert res.history.shape == (K + 1,)
    assert np.all(np.diff(res.history) <= 0)
    assert res.history[-1] == res.best_fitness
    evaluated = np.concatenate(rec.batches)
    assert res.best_fitness == pytest.approx(rec.fn(evaluated).min())
    assert res.best.shape == (D,)


@pytest.mark.parametrize("variant", VARIANTS)
def test_bounds_respected_and_periodic_free(variant):
    D = 4
    lo, hi = np.array([-1.0, -1.0, -1.0, -1.0]), np.array([1.0, 1.0, 1.0, 1.0])
    periodic = np.array([False, False, False, True])
    c = np.array([3.0, -0.5, 0.2, 2.5])  # dim 0 optimum beyond the limit, dim 3 periodic
    opt = make_optimiser(config(variant, particles=40, iterations=40), D, lo, hi, periodic)
    rec = Recorder(sphere(c))
    res = opt.step(rec, np.zeros(D), np.full(D, 1.5), np.random.default_rng(1))
    pts = np.concatenate(rec.batches)
    assert np.all(pts[:, :3] >= lo[:3]) and np.all(pts[:, :3] <= hi[:3])
    assert pts[:, 3].max() > 1.0  # periodic dimension not clipped
    assert res.best[0] == pytest.approx(1.0, abs=0.05)
    assert res.best[3] == pytest.approx(2.5, abs=0.3)


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("velocity_init", ["zero", "gaussian"])
def test_deterministic_given_seed(variant, velocity_init):
    D = 6
    lo, hi = box(D, 4)
    fn = rastrigin(np.full(D, 0.3))

    def run(seed):
        opt = make_optimiser(config(variant, particles=24, iterations=6, velocity_init=velocity_init), D, lo, hi)
        rng = np.random.default_rng(seed)
        out = [opt.step(fn, np.zeros(D), np.ones(D), rng) for _ in range(2)]
        return np.concatenate([np.r_[r.best, r.history] for r in out])

    a, b, c = run(11), run(11), run(12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_buffers_kept_between_frames(algorithm):
    D = 3
    opt = make_optimiser(SwarmConfig(algorithm=algorithm, particles=10, iterations=2), D, *box(D, 2))
    buffers = {name: getattr(opt, name) for name in ("x", "v", "p", "u") if hasattr(opt, name)}
    for _ in range(2):
        opt.step(sphere(np.zeros(D)), np.zeros(D), np.ones(D), np.random.default_rng(0))
    for name, buf in buffers.items():
        assert getattr(opt, name) is buf


def test_nan_fitness_never_selected():
    D = 3
    opt = make_optimiser(SwarmConfig(algorithm="rapso", particles=20, iterations=5), D, *box(D, 2))

    def fn(x):
        f = np.sum(x**2, axis=1)
        f[x[:, 0] < 0] = np.nan
        return f

    res = opt.step(fn, np.zeros(D), np.ones(D), np.random.default_rng(0))
    assert np.isfinite(res.best_fitness) and res.best[0] >= 0


def test_wrong_fitness_shape_rejected():
    opt = make_optimiser(SwarmConfig(algorithm="pso", particles=8, iterations=1), 2, *box(2, 1))
    with pytest.raises(ValueError):
        opt.step(lambda x: np.zeros(3), np.zeros(2), np.ones(2), np.random.default_rng(0))


def test_factory_and_config_validation():
    lo, hi = box(4, 1)
    classes = {"pso": PSO, "apso": APSO, "rapso": RAPSO, "apf": APF}
    for name, cls in classes.items():
        assert type(make_optimiser(SwarmConfig(algorithm=name), 4, lo, hi)) is cls
    assert isinstance(make_optimiser(SwarmConfig(swarms=4), 4, lo, hi), SubSwarms)
    assert make_optimiser(SwarmConfig(algorithm="pso"), 4, lo, hi).chi == pytest.approx(0.7298, abs=1e-4)
    for bad in (dict(algorithm="ga"), dict(particles=0), dict(weight="x"), dict(algorithm="pso", c1=1.0, c2=1.0),
                dict(swarms=0), dict(apf_survival=1.5)):
        with pytest.raises(ValueError):
            SwarmConfig(**bad)
    with pytest.raises(Exception):
        SwarmConfig().particles = 5  # frozen


def test_rapso_record_follows_weights():
    """The record G drawn at an iteration favours the particles with the best personal bests."""
    D = 2
    opt = RAPSO(SwarmConfig(algorithm="rapso", particles=200, iterations=1, beta=20.0), D, *box(D, 5))
    rng = np.random.default_rng(0)
    opt.begin(np.zeros(D), np.ones(D), rng)
    opt.init(np.sum(opt.x**2, axis=1))
    opt.propose(1, rng)
    u = opt.u
    drawn = opt.last_record
    assert np.mean(u[drawn]) < 0.5 * np.mean(u)
    assert np.all(np.diff(opt.last_weights[np.argsort(opt.u_smooth)]) <= 1e-15)


# -- noisy multimodal tracking: RAPSO vs PSO at equal budget ---------------------------
def noisy_tracking_error(algorithm: str, seed: int, frames: int = 30, D: int = 12) -> float:
    """Mean RMS error (per dimension) of the estimate against a drifting optimum, with a
    multimodal fitness in [0, 1] and Gaussian observation noise (std 0.03) on every evaluation."""
    rng = np.random.default_rng(seed)
    world = np.random.default_rng(seed + 1000)
    opt = make_optimiser(SwarmConfig(algorithm=algorithm, particles=100, iterations=10), D, *box(D, 10))
    c = np.zeros(D)
    est = np.zeros(D)
    errors = []
    for _ in range(frames):
        c = c + 0.15 * world.standard_normal(D)
        target = c.copy()

        def fitness(x):
            d = x - target
            ripples = 0.15 * np.mean(1.0 - np.cos(2 * np.pi * d / 0.7), axis=1)
            clean = 1.0 - np.exp(-np.mean(d * d, axis=1) / 0.5) * (1.0 - ripples)
            return np.clip(clean + 0.03 * world.standard_normal(x.shape[0]), 0.0, 1.0)

        est = opt.step(fitness, est, np.full(D, 0.3), rng).best
        errors.append(np.sqrt(np.mean((est - c) ** 2)))
    return float(np.mean(errors))


def test_rapso_beats_pso_on_noisy_multimodal_tracking():
    seeds = range(10)
    pso = np.array([noisy_tracking_error("pso", s) for s in seeds])
    rapso = np.array([noisy_tracking_error("rapso", s) for s in seeds])
    assert rapso.mean() < 0.95 * pso.mean()
    assert np.mean(rapso < pso) >= 0.7


# -- mirrored basins (the tracker's limb swaps) ----------------------------------------
SWAP = np.array([1, 0, 3, 2, 4, 5])          # swap dims 0 <-> 1 and 2 <-> 3 ("left" and "right")


def mirrored(variant: str, main: int, per: int, perms, iterations: int = 10, half: float = 2.0) -> MirroredSwarms:
    D = 6
    perms = np.atleast_2d(perms)
    return MirroredSwarms(make_optimiser(config(variant, particles=main, iterations=iterations), D, *box(D, half)),
                          [make_optimiser(config(variant, particles=per, iterations=iterations), D, *box(D, half))
                           for _ in perms], perms)


@pytest.mark.parametrize("variant", ALGORITHMS)
def test_mirrored_swarms_share_one_call_per_iteration(variant):
    """One fitness call of all particles per iteration; the main swarm's rows are drawn as
    it would draw them alone, the mirrors' around their permuted centres."""
    D, center, sigma = 6, np.array([1.0, -1.0, 0.5, -0.5, 0.0, 0.2]), np.full(6, 0.05)
    perms = np.stack([SWAP, np.array([0, 1, 3, 2, 4, 5])])
    opt = mirrored(variant, 40, 10, perms, iterations=3, half=3.0)
    alone = make_optimiser(config(variant, particles=40, iterations=3), D, *box(D, 3.0))
    a, b = Recorder(sphere(np.zeros(D))), Recorder(sphere(np.zeros(D)))
    res = opt.step(b, center, sigma, np.random.default_rng(4))
    alone.step(a, center, sigma, np.random.default_rng(4))
    assert res.evaluations == 60 * 4 and [len(x) for x in b.batches] == [60] * 4
    np.testing.assert_allclose(b.batches[0][:40], a.batches[0])
    for j, perm in enumerate(perms):
        rows = b.batches[0][40 + 10 * j: 50 + 10 * j]
        assert np.abs(rows.mean(axis=0) - center[perm]).max() < 0.06, (j, rows.mean(axis=0))
    assert res.best_fitness == min(res.swarm_best_fitness) and 0 <= opt.last_basin <= 2


def two_basins(better: np.ndarray, worse: np.ndarray, gap: float = 0.1):
    """Two narrow wells, ``better`` deeper by ``gap``: a swarm re-diversified at ``worse`` with a
    small sigma never reaches ``better``."""
    def f(x):
        a = np.sum((x - better) ** 2, axis=1)
        b = np.sum((x - worse) ** 2, axis=1)
        return np.minimum(1.0 - np.exp(-a / 0.1), 1.0 - (1.0 - gap) * np.exp(-b / 0.1))
    return f


@pytest.mark.parametrize("variant", ALGORITHMS)
def test_a_mirror_swarm_finds_the_swapped_basin(variant):
    """Centre in the worse well, the better well near the centre with its sides swapped: the
    mirror swarm wins there (``last_basin`` 1); without that basin, the main swarm stays in
    its well and wins (``last_basin`` 0)."""
    worse = np.array([0.6, -0.6, 0.3, -0.3, 0.0, 0.1])
    for better, basin in ((worse[SWAP] + 0.03, 1), (worse[SWAP] + 1.0, 0)):
        opt = mirrored(variant, 50, 10, SWAP)
        res = opt.step(two_basins(better, worse), worse, np.full(6, 0.05), np.random.default_rng(1))
        assert opt.last_basin == basin, (better, res.best, res.swarm_best_fitness)
        assert np.linalg.norm(res.best - (better if basin else worse)) < 0.1, res.best


def test_mirrored_swarms_are_checked():
    with pytest.raises(ValueError, match="one permutation per mirror"):
        MirroredSwarms(make_optimiser(SwarmConfig(particles=20), 6, *box(6, 1)), [], SWAP[None])
    with pytest.raises(ValueError, match="permutations of the 6 dofs"):
        mirrored("pso", 20, 4, np.array([0, 1, 2]))
    with pytest.raises(ValueError, match="as many iterations"):
        MirroredSwarms(make_optimiser(SwarmConfig(particles=20, iterations=3), 6, *box(6, 1)),
                       [make_optimiser(SwarmConfig(particles=4, iterations=2), 6, *box(6, 1))], SWAP[None])


def test_steps_is_step_as_a_generator():
    """The frame loop driven by hand (yield positions, send fitness) gives step's result."""
    from swarmcap.swarm import MirroredSwarms, SwarmConfig, make_optimiser
    from swarmcap.swarm.pso import checked, drive

    def sphere(x):
        return np.sum((x - 0.3) ** 2, axis=1)

    dim = 5
    bounds = dict(dim=dim, lower=-np.ones(dim), upper=np.ones(dim))
    for algo in ("pso", "rapso"):
        cfg = SwarmConfig(algorithm=algo, particles=16, iterations=6)
        perms = np.array([[1, 0, 2, 3, 4]])
        makers = [lambda: make_optimiser(cfg, **bounds),
                  lambda: MirroredSwarms(make_optimiser(cfg, **bounds), [make_optimiser(cfg.with_(particles=4), **bounds)],
                                         perms)]
        for make in makers:
            want = make().step(sphere, np.zeros(dim), np.full(dim, 0.4), np.random.default_rng(3))
            steps = make().steps(np.zeros(dim), np.full(dim, 0.4), np.random.default_rng(3))
            x, calls = next(steps), 1
            try:
                while True:
                    x = steps.send(checked(sphere(x), x))
                    calls += 1
            except StopIteration as done:
                got = done.value
            assert calls == cfg.iterations_run + 1
            np.testing.assert_array_equal(got.best, want.best)
            np.testing.assert_array_equal(got.history, want.history)
            again = drive(make().steps(np.zeros(dim), np.full(dim, 0.4), np.random.default_rng(3)), sphere)
            np.testing.assert_array_equal(again.best, want.best)
    with pytest.raises(ValueError, match="shape"):
        checked(np.zeros(3), np.zeros((4, dim)))
    np.testing.assert_array_equal(checked([np.nan, 1.0], np.zeros((2, dim))), [np.inf, 1.0])
