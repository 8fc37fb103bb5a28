"""Ocelli (sensors/ocelli.py, reference Eq. 21): symmetry, small-angle gain k_o, signs, range,
quadrature convergence, off-zenith light sources, the three sky models, use inside a FlightModel.

Measured with the defaults (latitude 55 deg, half-angle 30 deg, 3 x 8 points per cone) under the
default OutdoorSky (sun at the zenith, I_max 1, I_min 0.1, sharpness 2): k_o = 0.8233 per rad;
y1 rises monotonically with roll (y2 with pitch) up to 64 deg.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

import vifs_sym as vs
from vifs_sym.environment import Environment, IndoorLamp, OutdoorSky, Sky, TableSky
from vifs_sym.frames import euler_to_rotation
from vifs_sym.integrators import Simulator
from vifs_sym.sensors.ocelli import Ocelli, ocelli_gain, ocelli_jacobian

SKY = OutdoorSky()  # sun at the zenith: I = I_min + dI ((1 + z) / 2)^2
DI = SKY.i_max - SKY.i_min
LAT, ALPHA = math.radians(55.0), math.radians(30.0)
RNG = np.random.default_rng(3)
ATTITUDES = [tuple(a) for a in RNG.uniform([-1.0, -1.0, -math.pi], [1.0, 1.0, math.pi], (6, 3))]


@pytest.fixture(scope="module")
def ocelli():
    return Ocelli()


def _reader(sensor, sky):
    """The sensor's outputs as a Function of (euler, position), mapped over columns."""
    return sensor.function(sky).map(len(ATTITUDES))


def _sweep(sensor, sky, axis):
    """y1 against roll (axis 0) or y2 against pitch (axis 1), CasADi-mapped over angles."""
    a = ca.SX.sym("a")
    euler = [a, 0, 0] if axis == 0 else [0, a, 0]
    y = sensor.response(euler_to_rotation(*euler), ca.DM.zeros(3), sky)[axis]
    return ca.Function("sweep", [a], [y]).map(1)


def _closed_form_k2(axes_inertial, sun, half_angle):
    """Cone-mean intensity of I_min + dI ((1 + s.d)/2)^2 from the moments of the uniform
    spherical cap: u = cos(theta) is uniform on [cos alpha, 1], so E[u] = (1 + c)/2,
    E[u^2] = (1 + c + c^2)/3, and the transverse part of d is isotropic."""
    c = math.cos(half_angle)
    m1, m2 = (1 + c) / 2, (1 + c + c * c) / 3
    sa = axes_inertial @ sun
    e_sd2 = sa**2 * m2 + (1 - sa**2) * (1 - m2) / 2
    return SKY.i_min + DI / 4 * (1 + 2 * m1 * sa + e_sd2)


def test_upright_symmetric_sky_reads_zero_for_any_yaw(ocelli):
    """Sun at the zenith, body upright: the four receptors see the same light (yaw does not
    change elevations), so y1 = y2 = 0 to round-off and I1 = I2 = I3 = I4."""
    for yaw in np.linspace(-math.pi, math.pi, 9):
        y = ocelli.measure(0.0, 0.0, yaw, SKY)
        assert abs(y[0]) < 1e-14 and abs(y[1]) < 1e-14
        assert np.ptp(y[2:]) < 1e-14


def test_cone_mean_matches_spherical_cap_moments(ocelli):
    """For the quadratic sky (sharpness 2) the cone means have a closed form from the cap's
    moments; the 3 x 8 rule is exact for degree <= 5, so it must agree to round-off at any
    attitude. The receptor axes are written out here from the documented geometry."""
    cl, sl = math.cos(LAT), math.sin(LAT)
    axes_b = np.array([[0, cl, sl], [0, -cl, sl], [-cl, 0, sl], [cl, 0, sl]])
    sun = np.array([0.0, 0.0, 1.0])
    for att in ATTITUDES:
        R = np.array(euler_to_rotation(*[ca.DM(a) for a in att]))
        ref = _closed_form_k2(axes_b @ R.T, sun, ALPHA)
        y = ocelli.measure(*att, SKY)
        np.testing.assert_allclose(y[2:], ref, atol=1e-14)
        np.testing.assert_allclose(y[:2], [ref[0] - ref[1], ref[2] - ref[3]], atol=1e-14)


def test_small_angle_gain_and_signs(ocelli):
    """y1 ~ k_o roll, y2 ~ k_o pitch with k_o > 0 (Eq. 21 text). Checked against the closed
    form dy1/droll = dI cos(l) (E[u] + sin(l) (3 E[u^2] - 1)/2) (derivative of the cap-moment
    formula at upright), the exact Jacobian being diagonal, and the ratio y/angle -> k_o with an
    error O(angle^2) (y1 is odd in roll by the left-right mirror symmetry)."""
    c = math.cos(ALPHA)
    m1, m2 = (1 + c) / 2, (1 + c + c * c) / 3
    k_closed = DI * math.cos(LAT) * (m1 + math.sin(LAT) * (3 * m2 - 1) / 2)
    k_o = ocelli_gain(ocelli, SKY)
    print(f"k_o = {k_o:.6f} per rad (closed form {k_closed:.6f})")
    assert k_o > 0 and k_o == pytest.approx(k_closed, rel=1e-13)
    J = ocelli_jacobian(ocelli, SKY, yaw=0.7)
    np.testing.assert_allclose(J, [[k_o, 0], [0, k_o]], atol=1e-13)
    errs = []
    for a in (0.1, 0.03, 0.01):
        r1 = ocelli.measure(a, 0, 0, SKY)[0] / (k_o * a)
        r2 = ocelli.measure(0, a, 0, SKY)[1] / (k_o * a)
        assert r1 == pytest.approx(r2, abs=1e-13)  # roll and pitch are rotated copies
        errs.append(1 - r1)
    # O(a^2): shrinking a by 10 / 3 and 3 shrinks the error by their squares (to 1 %)
    assert errs[0] / errs[1] == pytest.approx((0.1 / 0.03) ** 2, rel=0.01)
    assert errs[1] / errs[2] == pytest.approx(9.0, rel=0.01)
    # right signs: right wing down -> the left receptor brighter; nose down -> the rear brighter
    y = ocelli.measure(math.radians(10), 0, 0, SKY)
    assert y[0] > 0 and y[2] > y[3]
    y = ocelli.measure(0, math.radians(10), 0, SKY)
    assert y[1] > 0 and y[4] > y[5]


def test_no_cross_coupling(ocelli):
    """Pure roll leaves the fore-aft pair symmetric (the x -> -x mirror commutes with Rx and
    leaves the zenith sky alone), so y2 = 0 under any roll; likewise y1 = 0 under pure pitch."""
    for a in np.radians([-80, -30, 5, 45, 80]):
        assert abs(ocelli.measure(a, 0, 0.4, SKY)[1]) < 1e-14
        assert abs(ocelli.measure(0, a, 0.4, SKY)[0]) < 1e-14


def test_monotonic_range(ocelli):
    """y1 rises strictly with roll over +-60 deg (and y2 with pitch). Reference for where it
    stops: for point receptors under the quadratic sky, y1 ~ sin(phi)(1 + sin(l) cos(phi)), whose
    maximum is at cos(phi) = (sqrt(1 + 8 sin^2 l) - 1) / (4 sin l) (62.3 deg at l = 55 deg); the
    cone version peaks a little later (measured: 64 deg)."""
    ang = np.radians(np.linspace(-60, 60, 241))
    for axis in (0, 1):
        y = np.array(_sweep(ocelli, SKY, axis).map(ang.size)(ang[None, :])).ravel()
        assert np.all(np.diff(y) > 0)
    sl = math.sin(LAT)
    peak_closed = math.acos((math.sqrt(1 + 8 * sl * sl) - 1) / (4 * sl))
    fine = np.radians(np.linspace(50, 80, 30001))
    for sensor, lo, hi in ((Ocelli(half_angle=0.0), None, None), (ocelli, 60, 70)):
        y = np.array(_sweep(sensor, SKY, 0).map(fine.size)(fine[None, :])).ravel()
        peak = fine[np.argmax(y)]
        print(f"half-angle {math.degrees(sensor.params.half_angle):.0f} deg: "
              f"y1 peaks at roll {math.degrees(peak):.2f} deg")
        if lo is None:
            assert peak == pytest.approx(peak_closed, abs=2e-5)
        else:
            assert math.radians(lo) < peak < math.radians(hi)


def test_quadrature_converges():
    """For skies that are not low-degree polynomials (the indoor lamp, sharpness 8; an outdoor
    sky of sharpness 6.5 off zenith) the default 3 x 8 rule agrees with a 12 x 48 rule to 1e-7,
    and a 4 x 12 rule to 1e-12 (the rule converges spectrally for a smooth integrand)."""
    euler = np.array(ATTITUDES).T
    pos = np.zeros((3, euler.shape[1]))
    for sky in (IndoorLamp(), OutdoorSky(sun_elevation=0.6, sun_azimuth=1.0, sharpness=6.5)):
        ref = np.array(_reader(Ocelli(n_polar=12, n_azimuth=48), sky)(euler, pos))
        for order, tol in (((3, 8), 1e-7), ((4, 12), 1e-12)):
            s = Ocelli(n_polar=order[0], n_azimuth=order[1])
            np.testing.assert_allclose(np.array(_reader(s, sky)(euler, pos)), ref, atol=tol)


def test_narrow_cone_tends_to_point_intensity():
    """As the half-angle alpha -> 0 the cone mean tends to the point value I(axis) with an
    error O(alpha^2) (the mean of a smooth function over a small cap); the point receptor
    (alpha = 0) itself reads the sky function at its inertial axis, checked directly."""
    sky = IndoorLamp()
    point = Ocelli(half_angle=0.0)
    cl, sl = math.cos(LAT), math.sin(LAT)
    axes_b = np.array([[0, cl, sl], [0, -cl, sl], [-cl, 0, sl], [cl, 0, sl]])
    errs = []
    for alpha in (1e-1, 1e-2, 1e-3):
        s = Ocelli(half_angle=alpha)
        errs.append(max(np.abs(s.measure(*a, sky) - point.measure(*a, sky)).max()
                        for a in ATTITUDES[:3]))
    assert errs[1] / errs[0] == pytest.approx(1e-2, rel=0.05)
    assert errs[2] / errs[1] == pytest.approx(1e-2, rel=0.05)
    for att in ATTITUDES[:3]:
        R = np.array(euler_to_rotation(*[ca.DM(a) for a in att]))
        direct = [float(sky.intensity(ca.DM(R @ a))) for a in axes_b]
        np.testing.assert_allclose(point.measure(*att, sky)[2:], direct, atol=1e-15)


@pytest.mark.parametrize("az_deg", [0.0, 30.0, 135.0, 250.0])
def test_off_zenith_sun_tilts_the_estimated_vertical_toward_it(ocelli, az_deg):
    """Sun at elevation 80 deg, azimuth az, body upright at yaw 0 (Fig. 11: the ocelli estimate
    where the light is). Checks: (a) the estimated vertical (-y2, y1, k_o) in the body frame
    leans toward the sun's azimuth; for this quadratic sky exactly (y1 ~ s_y, y2 ~ -s_x follow
    from the cap moments); (b) a sun tilted by 10 deg from the zenith reads as a body tilted the
    other way by 10 deg under a zenith sun (rotating the sky = rotating the body back), so for
    az = 0 it equals pitch = -10 deg (nose up); (c) with the body's dorsal axis on the sun
    (yaw = az, pitch = 90 deg - elevation) the outputs vanish, by symmetry about the sun."""
    el, az = math.radians(80.0), math.radians(az_deg)
    sky = OutdoorSky(sun_elevation=el, sun_azimuth=az)
    k_o = ocelli_gain(ocelli, SKY)
    y = ocelli.measure(0, 0, 0, sky)
    lean = math.atan2(y[0], -y[1])
    assert math.cos(lean - az) == pytest.approx(1.0, abs=1e-13)
    tilt = math.atan(math.hypot(y[0], y[1]) / k_o)
    assert math.degrees(tilt) == pytest.approx(10.0, abs=0.3)  # small-angle estimate
    if az_deg == 0.0:
        np.testing.assert_allclose(y, ocelli.measure(0, -math.radians(10), 0, SKY), atol=1e-14)
    for spin in (0.0, 0.8):  # any roll about the sun direction keeps the reading at zero
        zero = ocelli.response(
            euler_to_rotation(ca.DM(0), ca.DM(math.pi / 2 - el), ca.DM(az))
            @ euler_to_rotation(ca.DM(0), ca.DM(0), ca.DM(spin)), ca.DM.zeros(3), sky)
        assert np.abs(np.array(zero)[:2]).max() < 1e-14


def test_sharp_sun_off_zenith_leans_toward_it(ocelli):
    """A sharp sky (sharpness 6) is no longer quadratic: the lean of the estimated vertical
    follows the sun's azimuth only approximately; measured within 1 deg, and still exactly at
    the receptor and diagonal azimuths (mirror symmetries)."""
    for az_deg, tol in ((0.0, 1e-12), (45.0, 1e-12), (90.0, 1e-12), (20.0, 1.0), (65.0, 1.0)):
        sky = OutdoorSky(sun_elevation=math.radians(70), sun_azimuth=math.radians(az_deg),
                         sharpness=6.0)
        y = ocelli.measure(0, 0, 0, sky)
        lean = math.degrees(math.atan2(y[0], -y[1]))
        print(f"sun azimuth {az_deg:5.1f} deg: estimated lean {lean:8.4f} deg")
        assert lean == pytest.approx(az_deg, abs=tol)


def test_indoor_lamp_uses_position(ocelli):
    """IndoorLamp at (0, 0, 2): from right below, upright reads zero; from x = 0.5 the lamp is
    behind and above, so the rear receptor is brighter (y2 > 0, 'nose down' relative to the
    light); with the dorsal axis pointed at the lamp (yaw 180 deg, pitch 90 deg - elevation)
    the outputs vanish again."""
    lamp = IndoorLamp(lamp_position=(0.0, 0.0, 2.0))
    assert np.abs(ocelli.measure(0, 0, 0.3, lamp, (0, 0, 0))[:2]).max() < 1e-14
    y = ocelli.measure(0, 0, 0, lamp, (0.5, 0, 0))
    assert y[1] > 0 and abs(y[0]) < 1e-14
    elev = math.atan2(2.0, 0.5)
    y = ocelli.measure(0, math.pi / 2 - elev, math.pi, lamp, (0.5, 0, 0))
    assert np.abs(y[:2]).max() < 1e-14


class _Exact(Sky):
    """The smooth function the table is sampled from."""

    def intensity(self, d, position=None):
        return ca.exp(d[2]) + 0.2 * d[0] - 0.1 * d[0] * d[1]


def test_table_sky_reproduces_a_known_function(ocelli):
    """A TableSky sampled on a 5-deg grid from f(d) = exp(z) + 0.2 x - 0.1 x y: the ocelli
    outputs agree with those of f itself within twice the fit's largest error over the sphere
    (the cone means cannot differ by more), measured here on 20000 random directions."""
    lat = np.arange(-85.0, 86.0, 5.0)
    lon = np.arange(-180.0, 180.0, 5.0)
    LA, LO = np.meshgrid(np.radians(lat), np.radians(lon), indexing="ij")
    x, y, z = np.cos(LA) * np.cos(LO), np.cos(LA) * np.sin(LO), np.sin(LA)
    table = TableSky(lat, lon, np.exp(z) + 0.2 * x - 0.1 * x * y, degree=6)
    d = ca.SX.sym("d", 3)
    err = ca.Function("err", [d], [table.intensity(d) - _Exact().intensity(d)])
    pts = RNG.normal(size=(3, 20000))
    pts /= np.linalg.norm(pts, axis=0)
    max_err = float(np.abs(np.array(err.map(pts.shape[1])(pts))).max())
    print(f"TableSky fit: rms residual {table.rms_residual:.2e}, max error {max_err:.2e}")
    assert max_err < 1e-4  # a degree-6 fit of this smooth function
    euler, pos = np.array(ATTITUDES).T, np.zeros((3, len(ATTITUDES)))
    yt = np.array(_reader(ocelli, table)(euler, pos))
    ye = np.array(_reader(ocelli, _Exact())(euler, pos))
    assert np.abs(yt[2:] - ye[2:]).max() <= max_err
    assert np.abs(yt[:2] - ye[:2]).max() <= 2 * max_err


def test_inside_flight_model():
    """Ocelli in a FlightModel, run by the compiled Simulator for 3 wingbeats from a tilted
    start (open loop the body keeps rotating): the outputs exist by name, equal the sensor read
    at the simulated attitudes and position, and follow the attitude, y1 ~ k_o roll,
    y2 ~ k_o pitch, within the cubic small-angle remainder (y1 is odd in roll and even in pitch
    by the mirror symmetries, so y1 - k_o roll = O(roll (roll^2 + pitch^2)); bound used:
    k_o |roll| (roll^2 + pitch^2); the pure-roll cubic coefficient is 0.37 k_o, and along this
    run the remainder reaches 0.61 of the bound)."""
    sensor = Ocelli()
    ins = vs.Insect.preset("blowfly_mfi")
    m = vs.FlightModel(ins, sensors=[sensor], environment=Environment(sky=SKY))
    x0 = m.state.from_dict({"roll": 0.1, "pitch": -0.05, "yaw": 0.3}, m.x0)
    r = Simulator(m, steps_per_beat=40).run(3, x0=x0)
    names = sensor.output_names()
    assert names == ["ocelli_y1", "ocelli_y2", "ocelli_I1", "ocelli_I2", "ocelli_I3",
                     "ocelli_I4"]
    roll, pitch, yaw = (r.s(n)[:-1] for n in ("roll", "pitch", "yaw"))
    assert np.ptp(pitch) > 0.05  # the attitude really changes during the run
    for k in range(0, roll.size, 13):
        np.testing.assert_allclose(r.y[k, [r.output.index(n) for n in names]],
                                   sensor.measure(roll[k], pitch[k], yaw[k], SKY), atol=1e-12)
    k_o = ocelli_gain(sensor, SKY)
    bound = k_o * (roll**2 + pitch**2)
    assert np.all(np.abs(r.o("ocelli_y1") - k_o * roll) <= bound * np.abs(roll))
    assert np.all(np.abs(r.o("ocelli_y2") - k_o * pitch) <= bound * np.abs(pitch))


def test_renamed_sensor_names_its_own_primary_outputs():
    """Two ocelli in one FlightModel, one renamed: each sensor's primary outputs (what the plots
    show) carry its own name, are among its outputs and are its y1, y2. Checked against the
    closed form for point receptors under the zenith sky: a roll phi puts the left and right
    axes at elevations lambda +- phi, so y1 = I(lambda + phi) - I(lambda - phi) with
    I(e) = I_min + dI ((1 + sin e) / 2)^2, and the rear and front axes at the same elevation,
    so y2 = 0."""
    default = Ocelli()
    renamed = Ocelli(name="dorsal_ocelli", raw_outputs=False, half_angle=0.0)
    assert renamed.primary_outputs() == ["dorsal_ocelli_y1", "dorsal_ocelli_y2"]
    assert default.primary_outputs() == ["ocelli_y1", "ocelli_y2"]
    for s in (default, renamed):
        assert set(s.primary_outputs()) <= set(s.output_names())
    m = vs.FlightModel(vs.Insect.preset("blowfly_mfi"), sensors=[default, renamed],
                       environment=Environment(sky=SKY))
    roll = 0.2
    x = m.state.from_dict({"roll": roll}, m.x0)
    y = np.array(m.y_function(x, m.u0, m.p0, 0.0)).ravel()
    y1, y2 = (y[m.output.index(n)] for n in renamed.primary_outputs())

    def sky(elevation):
        return SKY.i_min + DI * ((1 + math.sin(elevation)) / 2) ** 2

    assert y1 == pytest.approx(sky(LAT + roll) - sky(LAT - roll), rel=1e-12)
    assert abs(y2) < 1e-15
    # the default sensor's primary outputs are its own y1, y2 (cones, so only the sign here)
    d1, d2 = (y[m.output.index(n)] for n in default.primary_outputs())
    assert d1 > 0 and abs(d2) < 1e-15
