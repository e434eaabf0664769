"""The two readings of the paper's annealing left open by its pseudo-code: how RAPSO keeps the
smoothed fitness u~ (``smoothing``) and how many iterations line 7 runs (``loop``)."""
import numpy as np
import pytest

from swarmcap.swarm import APSO, RAPSO, SwarmConfig, make_optimiser
from swarmcap.swarm import operators as ops
from swarmcap.track.config import TrackerConfig


def bowl(x):
    """Fitness in [0, 1), as the tracker's: 0 at the origin."""
    return 1.0 - np.exp(-np.sum(x * x, axis=1) / 4.0)


def drive(opt, rng, steps):
    """Run the ask/tell loop by hand; yield after each line-9 scaling (inside ``propose``)."""
    x = opt.begin(np.zeros(opt.dim), np.full(opt.dim, 1.5), rng)
    opt.init(bowl(x))
    for k in range(1, steps + 1):
        x = opt.propose(k, rng)
        yield k
        opt.update(k, bowl(x))


def inversions(u, weights):
    """Pairs (i, j) with u_i < u_j but w_i < w_j: a worse personal best weighted higher."""
    order = np.argsort(u, kind="stable")
    w = weights[order]
    return int(np.sum(np.diff(w) > 1e-15))


@pytest.mark.parametrize("smoothing", ["improved", "every"])
def test_weights_monotone_in_u_only_when_resmoothed(smoothing):
    cfg = SwarmConfig(algorithm="rapso", particles=80, iterations=12, smoothing=smoothing)
    opt = RAPSO(cfg, 3, np.full(3, -6.0), np.full(3, 6.0))
    bad = 0
    for k in drive(opt, np.random.default_rng(3), cfg.iterations_run):
        bad += inversions(opt.u, opt.last_weights)
        if smoothing == "every":
            assert np.allclose(opt.u_smooth, ops.smooth(opt.u, opt.alpha[k]))
    if smoothing == "every":
        assert bad == 0
    else:
        # u~ mixes the exponents of the iterations where each particle last improved
        assert bad > 0


def test_literal_smoothing_keeps_the_exponent_of_the_last_improvement():
    cfg = SwarmConfig(algorithm="rapso", particles=40, iterations=6, smoothing="improved")
    opt = RAPSO(cfg, 2, np.full(2, -6.0), np.full(2, 6.0))
    rng = np.random.default_rng(1)
    last = np.zeros(cfg.particles, dtype=int)
    x = opt.begin(np.zeros(2), np.ones(2), rng)
    opt.init(bowl(x))
    for k in range(1, cfg.iterations_run + 1):
        x = opt.propose(k, rng)
        f = bowl(x)
        last[f < opt.u] = k
        opt.update(k, f)
    expected = [ops.smooth(opt.u[i : i + 1], opt.alpha[last[i]])[0] for i in range(cfg.particles)]
    assert np.allclose(opt.u_smooth, expected)
    assert len(set(last)) > 1  # several exponents are really mixed


@pytest.mark.parametrize("algorithm", ["pso", "apso", "rapso", "apf"])
@pytest.mark.parametrize("loop, extra", [("1..K", 0), ("0..K", 1)])
def test_loop_sets_the_number_of_iterations(algorithm, loop, extra):
    N, K, D = 20, 5, 3
    cfg = SwarmConfig(algorithm=algorithm, particles=N, iterations=K, loop=loop)
    calls = []

    def fitness(x):
        calls.append(x.shape)
        return bowl(x)

    res = make_optimiser(cfg, D, np.full(D, -5.0), np.full(D, 5.0)).step(
        fitness, np.zeros(D), np.ones(D), np.random.default_rng(0))
    assert cfg.iterations_run == K + extra
    assert len(calls) == K + 1 + extra
    assert res.evaluations == cfg.evaluations == N * (K + 1 + extra)
    assert res.history.shape == (K + 1 + extra,)


def test_loop_sets_the_annealing_schedule():
    K = 20
    literal = APSO(SwarmConfig(algorithm="apso", iterations=K, loop="0..K"), 2, -np.ones(2), np.ones(2))
    shifted = APSO(SwarmConfig(algorithm="apso", iterations=K, loop="1..K"), 2, -np.ones(2), np.ones(2))
    # the paper's k = 0..K: the first iteration has alpha_0 = 0.1 (omega 1.32), alpha rises by 1/(K+1)
    assert literal.alpha.shape == (K + 2,)
    assert literal.alpha[1] == pytest.approx(0.1) and literal.factor(1) == pytest.approx(1.32)
    assert np.allclose(np.diff(literal.alpha[1:]), 1.0 / (K + 1))
    # k = 1..K: the first iteration already has alpha_1
    assert shifted.alpha.shape == (K + 1,)
    assert shifted.factor(1) == pytest.approx(-0.8 * (0.1 + 1 / (K + 1)) + 1.4)
    # both end on the paper's alpha_K (about 1: the unsmoothed fitness)
    assert literal.alpha[-1] == shifted.alpha[-1] == pytest.approx(0.1 + K / (K + 1))
    assert literal.alpha[0] == shifted.alpha[0] == pytest.approx(0.1)


def test_subswarms_follow_the_loop():
    cfg = SwarmConfig(algorithm="rapso", particles=30, iterations=4, swarms=3, loop="0..K")
    calls = []

    def fitness(x):
        calls.append(len(x))
        return bowl(x)

    res = make_optimiser(cfg, 2, -np.ones(2) * 5, np.ones(2) * 5).step(
        fitness, np.zeros(2), np.ones(2), np.random.default_rng(0))
    assert calls == [30] * 6 and res.evaluations == 180 == cfg.evaluations


def _weight_inversions_and_calls(cfg):
    """Run a ``make_optimiser(cfg)`` on the bowl; (weight inversions summed over iterations,
    number of fitness calls)."""
    opt = make_optimiser(cfg, 3, np.full(3, -6.0), np.full(3, 6.0))
    calls = [0]

    def fitness(x):
        calls[0] += 1
        return bowl(x)

    bad = 0
    rng = np.random.default_rng(3)
    x = opt.begin(np.zeros(3), np.full(3, 1.5), rng)
    opt.init(fitness(x))
    for k in range(1, cfg.iterations_run + 1):
        x = opt.propose(k, rng)
        bad += inversions(opt.u, opt.last_weights)
        opt.update(k, fitness(x))
    return bad, calls[0]


def test_options_come_from_the_swarm_table(tmp_path):
    """Non-default values in ``[swarm]`` reach the optimiser and change what it does."""
    default = TrackerConfig().with_(algorithm="rapso", particles=80, iterations=12).swarm_config()
    assert (default.smoothing, default.loop) == ("every", "1..K")
    assert _weight_inversions_and_calls(default) == (0, 13)       # re-smoothed: weights monotone in u
    path = tmp_path / "t.toml"
    path.write_text('[tracker]\nalgorithm = "rapso"\nparticles = 80\niterations = 12\n'
                    '[swarm]\nsmoothing = "improved"\nloop = "0..K"\n')
    cfg = TrackerConfig.load(path).swarm_config()
    assert (cfg.smoothing, cfg.loop) == ("improved", "0..K")
    bad, calls = _weight_inversions_and_calls(cfg)
    assert bad > 0 and calls == 14                                 # u~ as written; one more iteration
    for bad in ('smoothing = "always"', 'loop = "0..K+1"'):
        path.write_text(f"[swarm]\n{bad}\n")
        with pytest.raises(ValueError, match=str(path)):
            TrackerConfig.load(path)


def test_the_iterations_run_are_stated_where_loop_adds_one():
    from swarmcap.runs.whole_take import _optimisation_counts

    config = TrackerConfig().with_(particles=50, iterations=5)
    assert _optimisation_counts(config) == {"iterations_run": 5, "evaluations_per_frame": 300}
    literal = config.with_(swarm=tuple(sorted({**config.swarm_options, "loop": "0..K"}.items())))
    assert literal.swarm_config().iterations == 5
    assert _optimisation_counts(literal) == {"iterations_run": 6, "evaluations_per_frame": 350}
