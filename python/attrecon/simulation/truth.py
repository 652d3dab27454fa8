"""The truth a simulated arc flies: parameters drawn from the scenario and the seed, and the
initial attitude and rate.

Every random draw comes from its own child of the run's seed (numpy ``SeedSequence.spawn``),
so adding a draw for one component never changes another's: the same seed gives the same
misalignments whatever else a scenario varies.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from attrecon import _core
from attrecon.rotations import compose, major_principal_axis, sensor_frame_from_line_of_sight
from attrecon.scenario import Scenario
from attrecon.simulation.field_error import FieldError
from attrecon.simulation.gyro_css import CssTruth, GyroTruth
from attrecon.simulation.sensors import (
    HorizonSensorTruth,
    MagnetometerTruth,
    SunSensorTruth,
    random_misalignment,
)

# Independent random streams of a run, by name (the order is part of the format of a seed).
#: Body +z, the axis the nutation is measured from with ``nutation_axis = "body_z"``.
_Z_BODY = np.array([0.0, 0.0, 1.0])

STREAMS = (
    "inertia",
    "initial_attitude",
    "sun_misalignment",
    "mag_misalignment",
    "hor_misalignment",
    "field_error",
    "sun_noise",
    "mag_noise",
    "horizon_noise",
    # Each fault's own stream is a child of this one (simulation/faults.py).
    "faults",
    # Appended: a child's draws depend on its position only, so the streams above keep theirs.
    "sighting_misalignment",
    "sighting_noise",
    "gyro",
    "gyro_bias",
    "gyro_noise",
    "css",
    "css_noise",
)


def random_streams(seed: int) -> dict[str, np.random.Generator]:
    children = np.random.SeedSequence(seed).spawn(len(STREAMS))
    return {
        name: np.random.default_rng(child) for name, child in zip(STREAMS, children, strict=True)
    }


@dataclass(frozen=True)
class Truth:
    """Everything the simulator knows and the ground does not."""

    inertia_kg_m2: np.ndarray
    q_body_gcrs_0: np.ndarray
    omega_body_rad_s_0: np.ndarray
    sun_sensor: SunSensorTruth
    magnetometer: MagnetometerTruth
    horizon_sensor: HorizonSensorTruth
    dq_sun: np.ndarray
    dq_mag: np.ndarray
    dq_hor: np.ndarray
    field_error: FieldError
    gyro: GyroTruth | None = None
    css: CssTruth | None = None

    def parameters_json(self, scenario: Scenario) -> dict:
        """The truth parameters file (``truth_parameters.json``)."""
        t = scenario.truth
        return {
            "inertia_kg_m2": self.inertia_kg_m2.tolist(),
            "initial_q_body_gcrs": self.q_body_gcrs_0.tolist(),
            "initial_omega_body_rad_s": self.omega_body_rad_s_0.tolist(),
            "misalignment": {
                "convention": "A_sensor_body = A(dq) A_sensor_body_nominal; [w, x, y, z]",
                "dq_sun": self.dq_sun.tolist(),
                "dq_mag": self.dq_mag.tolist(),
                "dq_hor": self.dq_hor.tolist(),
                "q_sun_body": self.sun_sensor.q_sensor_body.tolist(),
                "q_mag_body": self.magnetometer.q_sensor_body.tolist(),
                "q_hor_body": self.horizon_sensor.q_sensor_body.tolist(),
            },
            "mag_bias_nT": self.magnetometer.bias_nT.tolist(),
            "eddy_factor_N_m_s_T2": t.eddy_factor_N_m_s_T2,
            "residual_dipole_body_A_m2": t.residual_dipole_body_A_m2.tolist(),
            "drag_coefficient": t.drag_coefficient,
            "drag_area_m2": t.drag_area_m2,
            "centre_of_pressure_body_m": t.centre_of_pressure_body_m.tolist(),
            "srp_windmill_torque_N_m": t.srp_windmill_torque_N_m,
            "gravity_gradient": t.gravity_gradient,
            "field_error": {
                "rms_nT": t.field_error_rms_nT,
                "correlation_s": t.field_error_correlation_s,
            },
            "co2_height_model": {
                "formula": "h = h0 + dh cos(2 * geocentric latitude of the tangent point)",
                "h0_km": self.horizon_sensor.co2_height_km,
                "dh_km": self.horizon_sensor.co2_height_latitude_variation_km,
            },
            "horizon_trigger_delay_s": self.horizon_sensor.trigger_delay_s,
            **self._gyro_css_json(),
        }

    def _gyro_css_json(self) -> dict:
        out = {}
        if self.gyro is not None:
            out["gyro"] = {
                "convention": "reading = M A(q_gyro_body) omega_body + bias + noise",
                "matrix_M": self.gyro.matrix.tolist(),
                "initial_bias_rad_s": self.gyro.bias_rad_s.tolist(),
                "bias_random_walk_rad_s_per_sqrt_s": self.gyro.bias_random_walk_rad_s_per_sqrt_s,
            }
        if self.css is not None:
            out["css"] = {
                "convention": "current = scale (lit cos+ + albedo) + offset + noise",
                "scale_mA": self.css.scale_mA.tolist(),
                "offset_mA": self.css.offset_mA.tolist(),
                "albedo_fraction": self.css.albedo_fraction,
            }
        return out


def _perturbed_inertia(rng, nominal: np.ndarray, fraction: float) -> np.ndarray:
    """Each element of the nominal inertia off by ``fraction`` of itself, with a random sign
    (symmetric; positive definite is checked)."""
    signs = rng.choice([-1.0, 1.0], size=(3, 3))
    signs = np.triu(signs) + np.triu(signs, 1).T
    inertia = nominal * (1.0 + fraction * signs)
    if np.any(np.linalg.eigvalsh(inertia) <= 0.0):
        raise ValueError("the perturbed inertia is not positive definite")
    return inertia


def _perpendicular_unit(rng, axis: np.ndarray) -> np.ndarray:
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    phase = rng.uniform(0.0, 2.0 * np.pi)
    return np.cos(phase) * e1 + np.sin(phase) * e2


def _tilt(rng, axis: np.ndarray, angle_rad: float) -> np.ndarray:
    return np.cos(angle_rad) * axis + np.sin(angle_rad) * _perpendicular_unit(rng, axis)


def initial_state(rng, scenario: Scenario, inertia: np.ndarray, sun_gcrs_0: np.ndarray):
    """The angular momentum at ``spin_axis_sun_offset_deg`` from the Sun; the truth inertia's
    major principal axis (or body +z, as ``nutation_axis`` says) at the nutation half-cone
    from it; a random phase about that axis; and the rate whose angular momentum ``I ω`` lies
    along the momentum's direction with a spin component of 2π/period about body +z."""
    t = scenario.truth
    if t.initial_rate_body_rad_s is not None:
        # A tumble: any attitude (a uniform rotation), the rate as given.
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        return (q if q[0] >= 0 else -q), np.array(t.initial_rate_body_rad_s, dtype=float)
    h_gcrs = _tilt(rng, sun_gcrs_0, np.radians(t.spin_axis_sun_offset_deg))
    axis_gcrs = _tilt(rng, h_gcrs, np.radians(t.nutation_half_cone_deg))
    axis_body = major_principal_axis(inertia) if t.nutation_axis == "principal_axis" else _Z_BODY
    # The rotation that takes the axis in GCRS onto the axis in body axes, with a random
    # phase about it: the columns of each basis are the axis and two unit vectors across it.
    across_gcrs = _perpendicular_unit(rng, axis_gcrs)
    basis_gcrs = np.column_stack([axis_gcrs, across_gcrs, np.cross(axis_gcrs, across_gcrs)])
    # Across it in the body: body +x turned into the plane across the axis (exactly +x when
    # the axis is +z, so that "body_z" keeps the frame the random phase was drawn for).
    x_body = np.array([1.0, 0.0, 0.0]) if abs(axis_body[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    across_body = x_body - (x_body @ axis_body) * axis_body
    across_body /= np.linalg.norm(across_body)
    basis_body = np.column_stack([axis_body, across_body, np.cross(axis_body, across_body)])
    dcm_body_gcrs = basis_body @ basis_gcrs.T
    q_body_gcrs = _core.dcm_to_quat(dcm_body_gcrs)
    h_body = dcm_body_gcrs @ h_gcrs
    omega = np.linalg.solve(inertia, h_body)
    omega *= (2.0 * np.pi / t.spin_period_s) / omega[2]
    return q_body_gcrs, omega


def draw_truth(scenario: Scenario, rng: dict, sun_gcrs_0: np.ndarray) -> Truth:
    """The truth of a run; ``rng`` holds the run's random streams (:func:`random_streams`)."""
    t = scenario.truth
    inertia = _perturbed_inertia(
        rng["inertia"], scenario.spacecraft.inertia_kg_m2, t.inertia_error_fraction
    )
    q0, omega0 = initial_state(rng["initial_attitude"], scenario, inertia, sun_gcrs_0)
    dq_sun = random_misalignment(rng["sun_misalignment"], t.sun_misalignment_deg)
    dq_mag = random_misalignment(rng["mag_misalignment"], t.mag_misalignment_deg)
    dq_hor = random_misalignment(rng["hor_misalignment"], t.hor_misalignment_deg)
    sun = scenario.sun_sensor
    mag = scenario.magnetometer
    hor = scenario.horizon_sensor
    q_hor_nominal = sensor_frame_from_line_of_sight(hor.line_of_sight_body)
    return Truth(
        inertia_kg_m2=inertia,
        q_body_gcrs_0=q0,
        omega_body_rad_s_0=omega0,
        sun_sensor=SunSensorTruth(
            q_sensor_body=compose(dq_sun, sun.q_sensor_body),
            field_of_view_half_deg=sun.field_of_view_half_deg,
            noise_deg=sun.noise_deg,
            quantization_deg=sun.quantization_deg,
            illumination_threshold=sun.illumination_threshold,
        ),
        magnetometer=MagnetometerTruth(
            q_sensor_body=compose(dq_mag, mag.q_sensor_body),
            bias_nT=t.mag_bias_nT,
            noise_nT=mag.noise_nT,
            quantization_nT=mag.quantization_nT,
        ),
        horizon_sensor=HorizonSensorTruth(
            q_sensor_body=compose(dq_hor, q_hor_nominal),
            timing_noise_s=hor.timing_noise_s,
            co2_height_km=hor.co2_height_km,
            co2_height_latitude_variation_km=t.co2_height_latitude_variation_km,
            trigger_delay_s=t.hor_trigger_delay_s,
        ),
        dq_sun=dq_sun,
        dq_mag=dq_mag,
        dq_hor=dq_hor,
        field_error=FieldError.draw(
            rng["field_error"], t.field_error_rms_nT, t.field_error_correlation_s
        ),
        gyro=(
            GyroTruth.draw(rng["gyro"], scenario.gyro, t.gyro) if scenario.gyro.available else None
        ),
        css=CssTruth.draw(rng["css"], scenario.css, t.css) if scenario.css.available else None,
    )
