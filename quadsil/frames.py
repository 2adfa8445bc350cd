"""The one place that converts between the internal frame and MAVLink's NED/FRD.

Internal frame (as in the paper, z up), following ROS REP-103:
  world ENU: x east, y north, z up;   body FLU: x forward, y left, z up.
  Attitude eta = (phi, theta, psi): ZYX Euler angles of R_b^e = Rz(psi) Ry(theta) Rx(phi),
  which maps body FLU vectors to world ENU.
MAVLink frame:
  world NED: x north, y east, z down; body FRD: x forward, y right, z down.

Both conversions are rotations by pi (ENU<->NED about (1,1,0)/sqrt2, FLU<->FRD about x),
so each function is its own inverse. In Euler angles the closed form is
  roll_frd = phi,  pitch_frd = -theta,  yaw_ned = pi/2 - psi   (tests check it).
Quaternions are (w, x, y, z), Hamilton convention, rotating body vectors into the world.

Geodetic positions use PX4's azimuthal-equidistant map projection about a home point on a
sphere of radius 6371 km (the same as PX4's `MapProjection`), so a foreign PX4 reading our
HIL_GPS and our own estimator agree on the local frame to the millimetre.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

EARTH_RADIUS_M = 6371000.0


def enu_to_ned(v: Sequence[float]) -> Vec3:
    """World ENU vector -> world NED vector (also NED -> ENU: the map is an involution)."""
    return (float(v[1]), float(v[0]), -float(v[2]))


ned_to_enu = enu_to_ned


def flu_to_frd(v: Sequence[float]) -> Vec3:
    """Body FLU vector -> body FRD vector (also FRD -> FLU)."""
    return (float(v[0]), -float(v[1]), -float(v[2]))


frd_to_flu = flu_to_frd


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def euler_internal_to_ned(eta: Sequence[float]) -> Vec3:
    """Internal (phi, theta, psi) of R_enu_flu -> (roll, pitch, yaw) of R_ned_frd, rad."""
    return (float(eta[0]), -float(eta[1]), wrap_pi(math.pi / 2.0 - float(eta[2])))


def euler_ned_to_internal(rpy: Sequence[float]) -> Vec3:
    """(roll, pitch, yaw) of R_ned_frd -> internal (phi, theta, psi) of R_enu_flu, rad."""
    return (float(rpy[0]), -float(rpy[1]), wrap_pi(math.pi / 2.0 - float(rpy[2])))


def euler_to_quat(roll: float, pitch: float, yaw: float) -> Quat:
    """ZYX Euler angles (rad) -> unit quaternion (w, x, y, z) of Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr = math.cos(roll / 2.0), math.sin(roll / 2.0)
    cp, sp = math.cos(pitch / 2.0), math.sin(pitch / 2.0)
    cy, sy = math.cos(yaw / 2.0), math.sin(yaw / 2.0)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quat_to_euler(q: Sequence[float]) -> Vec3:
    """Unit quaternion (w, x, y, z) -> ZYX Euler angles (roll, pitch, yaw), rad."""
    w, x, y, z = map(float, q)  # map: a generator costs more than the conversion
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0.0 or not math.isfinite(n):
        raise ValueError(f"quaternion {tuple(q)} is not a rotation")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    pitch = math.asin(s)
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def quat_to_rotmat(q: Sequence[float]) -> tuple[Vec3, Vec3, Vec3]:
    """Unit quaternion (w, x, y, z) -> rotation matrix rows (body -> world)."""
    w, x, y, z = map(float, q)  # map: a generator costs more than the conversion
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def rotmat_internal(phi: float, theta: float, psi: float) -> tuple[Vec3, Vec3, Vec3]:
    """R_b^e = Rz(psi) Ry(theta) Rx(phi) as rows (body FLU -> world ENU)."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return (
        (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        (-st, ct * sf, ct * cf),
    )


_rot_memo: tuple = ((), ())  # (eta tuple, its rows): the last attitude asked for, by identity


def rotmat_of_euler(eta: tuple[float, float, float]) -> tuple[Vec3, Vec3, Vec3]:
    """`rotmat_internal(*eta)`, remembered for the last `eta` tuple *object*: the plant's
    sensor model and its truth encoder ask for the same state's attitude each step. Keyed by
    identity, not value (0.0 == -0.0, but their sines differ in sign); the memo holds a
    reference, so the id cannot be reused by another tuple meanwhile."""
    global _rot_memo
    last, rows = _rot_memo
    if last is eta:
        return rows
    rows = rotmat_internal(eta[0], eta[1], eta[2])
    _rot_memo = (eta, rows)
    return rows


def quat_ned_frd_from_internal(eta: Sequence[float]) -> Quat:
    """Internal attitude (phi, theta, psi) -> quaternion of R_ned_frd as MAVLink sends it."""
    return euler_to_quat(*euler_internal_to_ned(eta))


def internal_from_quat_ned_frd(q: Sequence[float]) -> Vec3:
    """Quaternion of R_ned_frd (MAVLink) -> internal attitude (phi, theta, psi)."""
    return euler_ned_to_internal(quat_to_euler(q))


@dataclass(frozen=True)
class GeoOrigin:
    """Home point of the local frame: WGS84 latitude/longitude in degrees, altitude AMSL in m.

    The default is PX4 SITL's home (Zurich, 488 m).
    """

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    @cached_property
    def _trig(self) -> tuple[float, float, float, float]:
        """(lat0 rad, lon0 rad, sin lat0, cos lat0): the same values each projection computed
        itself before (the plant projects every step); not fields, so not in eq/hash/repr."""
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        return lat0, lon0, math.sin(lat0), math.cos(lat0)

    def ned_to_geodetic(self, north_m: float, east_m: float, down_m: float) -> Vec3:
        """Local NED (m) -> (lat_deg, lon_deg, alt_m AMSL). PX4 map projection, inverse."""
        lat0, lon0, sin_lat0, cos_lat0 = self._trig
        x_rad, y_rad = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
        c = math.hypot(x_rad, y_rad)
        if c == 0.0:
            lat, lon = lat0, lon0
        else:
            sin_c, cos_c = math.sin(c), math.cos(c)
            lat = math.asin(cos_c * sin_lat0 + x_rad * sin_c * cos_lat0 / c)
            lon = lon0 + math.atan2(y_rad * sin_c, c * cos_lat0 * cos_c - x_rad * sin_lat0 * sin_c)
        return (math.degrees(lat), math.degrees(lon), self.alt_m - down_m)

    def geodetic_to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> Vec3:
        """(lat_deg, lon_deg, alt_m AMSL) -> local NED (m). PX4 map projection, forward."""
        _, lon0, sin_lat0, cos_lat0 = self._trig
        lat, lon = math.radians(lat_deg), math.radians(lon_deg)
        sin_lat, cos_lat = math.sin(lat), math.cos(lat)
        cos_dlon = math.cos(lon - lon0)
        arg = max(-1.0, min(1.0, sin_lat0 * sin_lat + cos_lat0 * cos_lat * cos_dlon))
        c = math.acos(arg)
        k = 1.0 if abs(c) < 1e-12 else c / math.sin(c)
        north = k * (cos_lat0 * sin_lat - sin_lat0 * cos_lat * cos_dlon)
        east = k * cos_lat * math.sin(lon - lon0)
        return (north * EARTH_RADIUS_M, east * EARTH_RADIUS_M, self.alt_m - alt_m)
