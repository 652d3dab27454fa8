"""Fixtures the test modules share (the non-fixture code they share is in tests/support/)."""

import pytest

from attrecon.products.evaluate import Truth
from attrecon.products.solution import Solution
from support import arcs


@pytest.fixture(scope="session")
def one_orbit(tmp_path_factory):
    """One orbit of `alexis`, seed 1, smoothed: the folder with sim/ and rec/. Made once for the
    test run and shared by every module that reads it, so no test may write into it."""
    return arcs.one_orbit(tmp_path_factory.mktemp("one_orbit"))


@pytest.fixture
def short_arc(tmp_path):
    """Simulates and reconstitutes an arc under the test's tmp_path and loads the result:
    short_arc(scenario, duration_s, seed=1, smooth=False, name="", edit_spacecraft=None)
    -> (Solution, Truth), the products in tmp_path/name/sim and tmp_path/name/rec."""

    def run(scenario, duration_s, seed=1, smooth=False, name="", edit_spacecraft=None):
        folder = arcs.simulate_and_reconstitute(
            scenario, tmp_path / name, duration_s, seed, smooth, edit_spacecraft
        )
        return Solution.load(folder / "rec"), Truth.load(folder / "sim")

    return run
