"""Short arcs simulated and reconstituted: the simulator's products in FOLDER/sim, the
reconstitution's in FOLDER/rec, as a user would make them with `attrecon simulate` and
`attrecon reconstitute`."""

from collections.abc import Callable
from pathlib import Path

from attrecon.pipeline import reconstitute
from attrecon.scenario import Scenario, load_scenario
from attrecon.simulation.run import simulate

# The arc the product tests and the regression test share: one orbit of the default scenario.
ONE_ORBIT_SCENARIO = "alexis"
ONE_ORBIT_SEED = 1


def simulate_and_reconstitute(
    scenario: Scenario,
    folder: Path,
    duration_s: float,
    seed: int,
    smooth: bool,
    edit_spacecraft: Callable[[Path], None] | None = None,
) -> Path:
    """Simulates duration_s of the scenario into folder/sim, lets edit_spacecraft change the
    ground's spacecraft file there, and reconstitutes into folder/rec."""
    sim = folder / "sim"
    simulate(scenario, sim, duration_s=duration_s, seed=seed)
    if edit_spacecraft is not None:
        edit_spacecraft(sim / "spacecraft.toml")
    reconstitute(sim / "telemetry.csv", sim / "orbit.tle", folder / "rec", smooth=smooth)
    return folder


def one_orbit(folder: Path) -> Path:
    """One orbit of the default scenario, seed 1, reconstituted with the smoother."""
    scenario = load_scenario(ONE_ORBIT_SCENARIO)
    return simulate_and_reconstitute(
        scenario, folder, scenario.period_s, seed=ONE_ORBIT_SEED, smooth=True
    )
