"""Simple random search (paper Table 1): property tests of its invariants and exact step rules."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from weightlift_ros.search.srs import SimpleRandomSearch, SRSSettings


def bowl(center: np.ndarray, noise: float, rng: np.random.Generator):  # type: ignore[no-untyped-def]
    """A noisy quadratic cost, plus a failure plateau (like the trial's 500 Nm*s)."""
    def f(x: np.ndarray) -> float:
        y = float(np.sum((x - center) ** 2)) + noise * float(rng.normal())
        return 500.0 if y > 4.0 else y
    return f


dims = st.integers(1, 24)
seeds = st.integers(0, 2**32 - 1)
sigmas = st.floats(0.0, 2.0)
gammas = st.floats(0.0, 1.0)
fractions = st.floats(0.0, 1.0)


@settings(max_examples=60, deadline=None)
@given(k=dims, seed=seeds, sigma=sigmas, sigma_min=st.floats(0.0, 0.5), gamma=gammas,
       alpha=fractions, beta=fractions, n=st.integers(1, 60))
def test_best_never_worsens_and_is_the_minimum(k: int, seed: int, sigma: float, sigma_min: float,
                                               gamma: float, alpha: float, beta: float, n: int) -> None:
    rng = np.random.default_rng(seed)
    cost = bowl(rng.normal(size=k), 0.1, np.random.default_rng(seed + 1))
    opt = SimpleRandomSearch(rng.normal(size=k),
                             SRSSettings(sigma, sigma_min, gamma, alpha, beta), rng)
    seen: list[tuple[float, np.ndarray]] = []
    prev = np.inf
    for _ in range(n):
        x = opt.ask()
        y = cost(x)
        opt.tell(x, y)
        seen.append((y, x))
        assert opt.y_best <= prev
        prev = opt.y_best
    y_min = min(y for y, _ in seen)
    assert opt.y_best == y_min
    # x_best is the first point that reached the minimum (strict "<" in Table 1)
    first = next(x for y, x in seen if y == y_min)
    assert opt.x_best is not None
    np.testing.assert_array_equal(opt.x_best, first)


@settings(max_examples=60, deadline=None)
@given(seed=seeds, sigma=st.floats(1e-3, 2.0), sigma_min=st.floats(0.0, 0.5), gamma=gammas,
       n=st.integers(1, 80))
def test_sigma_schedule(seed: int, sigma: float, sigma_min: float, gamma: float, n: int) -> None:
    """Test point k (k = 0 is the first after the initial point) is drawn with
    sigma_k = max(gamma^k sigma0, sigma_min) - except that, as in Table 1, the very first test
    point uses sigma0 even when sigma0 < sigma_min (the floor applies from the first decay on)."""
    rng = np.random.default_rng(seed)
    opt = SimpleRandomSearch(np.zeros(3), SRSSettings(sigma, sigma_min, gamma, 0.3, 0.0), rng)
    x = opt.ask()
    opt.tell(x, 1.0)
    assert opt.sigma == sigma                       # the initial evaluation does not decay it
    for k in range(n):
        expect = sigma if k == 0 else max(gamma**k * sigma, sigma_min)
        assert opt.sigma == pytest.approx(expect, rel=1e-9, abs=1e-300)
        x = opt.ask()
        opt.tell(x, 2.0)
    assert opt.iterations == n


def test_perturbations_have_the_search_size() -> None:
    """dx ~ N(0, sigma^2 I): with gamma = 1 and a fixed base the test points' spread is sigma."""
    rng = np.random.default_rng(5)
    opt = SimpleRandomSearch(np.ones(24), SRSSettings(0.05, 0.01, 1.0, alpha=0.0, beta=0.0), rng)
    x = opt.ask()
    opt.tell(x, 0.0)                                 # the best: no later point beats it
    dx = []
    for _ in range(400):
        x = opt.ask()
        dx.append(x - 1.0)
        opt.tell(x, 1.0)
    d = np.array(dx)
    assert abs(d.mean()) < 0.002
    assert d.std() == pytest.approx(0.05, rel=0.03)


@settings(max_examples=40, deadline=None)
@given(seed=seeds, alpha=fractions, n=st.integers(1, 40), beta=st.sampled_from([0.0, 1.0]))
def test_the_base_point_steps_toward_the_test_point_or_the_best(seed: int, alpha: float, n: int,
                                                                 beta: float) -> None:
    """beta = 1: a random walk - the base point steps alpha of the way to each test point, whatever
    its cost; beta = 0: alpha of the way to the best point so far (this one included when it is
    the new best)."""
    rng = np.random.default_rng(seed)
    opt = SimpleRandomSearch(np.zeros(4), SRSSettings(0.3, 0.01, 0.9, alpha, beta), rng)
    cost = np.random.default_rng(seed + 7)
    x = opt.ask()
    opt.tell(x, 10.0)
    for _ in range(n):
        base = opt.base.copy()
        x = opt.ask()
        opt.tell(x, float(cost.uniform(0.0, 20.0)))
        assert opt.x_best is not None
        toward = x if beta == 1.0 else opt.x_best
        np.testing.assert_allclose(opt.base, base + alpha * (toward - base), rtol=0, atol=1e-12)


def test_alpha_one_beta_zero_jumps_to_the_best() -> None:
    rng = np.random.default_rng(0)
    opt = SimpleRandomSearch(np.zeros(2), SRSSettings(0.5, 0.01, 0.9, 1.0, 0.0), rng)
    x0 = opt.ask()
    opt.tell(x0, 5.0)
    x1 = opt.ask()
    opt.tell(x1, 6.0)                                # worse: back to the best (x0)
    np.testing.assert_array_equal(opt.base, x0)
    x2 = opt.ask()
    opt.tell(x2, 1.0)                                # better: jump to it
    np.testing.assert_array_equal(opt.base, x2)


@settings(max_examples=30, deadline=None)
@given(seed=seeds, beta=fractions)
def test_same_seed_same_sequence(seed: int, beta: float) -> None:
    def run() -> list[np.ndarray]:
        rng = np.random.default_rng(seed)
        opt = SimpleRandomSearch(np.full(5, 0.5), SRSSettings(0.1, 0.01, 0.95, 0.3, beta), rng)
        f = bowl(np.zeros(5), 0.0, np.random.default_rng(0))
        xs = []
        for _ in range(30):
            x = opt.ask()
            opt.tell(x, f(x))
            xs.append(x)
        return xs

    a, b = run(), run()
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


def test_different_seeds_differ() -> None:
    xs = []
    for seed in (1, 2):
        opt = SimpleRandomSearch(np.zeros(3), SRSSettings(0.1, 0.01, 0.95, 0.3, 0.0),
                                 np.random.default_rng(seed))
        opt.tell(opt.ask(), 1.0)
        xs.append(opt.ask())
    assert not np.array_equal(xs[0], xs[1])


def test_first_ask_is_the_initial_point() -> None:
    x0 = np.array([0.3, -0.2])
    opt = SimpleRandomSearch(x0, SRSSettings(0.1, 0.01, 0.95, 0.3, 0.0), np.random.default_rng(0))
    np.testing.assert_array_equal(opt.ask(), x0)
    assert opt.x_best is None and opt.y_best == np.inf


def test_ask_tell_misuse_raises() -> None:
    opt = SimpleRandomSearch(np.zeros(2), SRSSettings(0.1, 0.01, 0.95, 0.3, 0.0), np.random.default_rng(0))
    with pytest.raises(RuntimeError, match="must answer the point of the last ask"):
        opt.tell(np.zeros(2), 1.0)                   # no ask yet
    x = opt.ask()
    with pytest.raises(RuntimeError, match=r"tell\(\) the pending point before asking again"):
        opt.ask()
    with pytest.raises(RuntimeError, match="must answer the point of the last ask"):
        opt.tell(x + 1.0, 1.0)                       # a point it did not ask for
    with pytest.raises(ValueError, match="cost must be finite"):
        opt.tell(x, float("nan"))
    opt2 = SimpleRandomSearch(np.zeros(2), SRSSettings(0.1, 0.01, 0.95, 0.3, 0.0), np.random.default_rng(0))
    y = opt2.ask()
    opt2.tell(y, 1.0)
    with pytest.raises(RuntimeError):
        opt2.tell(y, 1.0)                            # told twice


@pytest.mark.parametrize(("field", "kwargs"), [
    ("alpha", {"alpha": 1.5}), ("beta", {"beta": -0.1}), ("gamma", {"gamma": 1.01}),
    ("sigma", {"sigma": float("nan")}), ("sigma_min", {"sigma_min": -1.0})])
def test_settings_validation_names_the_field(field: str, kwargs: dict[str, float]) -> None:
    base = {"sigma": 0.1, "sigma_min": 0.01, "gamma": 0.95, "alpha": 0.3, "beta": 0.0}
    base.update(kwargs)
    with pytest.raises(ValueError, match=rf"srs\.{field}: .* outside the allowed range"):
        SRSSettings(**base).validate()


@settings(max_examples=30, deadline=None)
@given(seed=seeds)
def test_test_points_stay_in_the_box(seed: int) -> None:
    lo, hi = np.full(3, -0.1), np.full(3, 0.1)
    opt = SimpleRandomSearch(np.array([0.09, -0.09, 0.0]), SRSSettings(1.0, 0.5, 1.0, 0.3, 0.0),
                             np.random.default_rng(seed), lo, hi)
    for _ in range(20):
        x = opt.ask()
        assert np.all(x >= lo) and np.all(x <= hi)
        opt.tell(x, float(np.sum(x)))
