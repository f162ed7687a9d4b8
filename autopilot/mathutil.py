"""Small vector and quaternion helpers on tuples of floats (faster than numpy at size 3-4).

Each is plain Python for Python callers and callable from the compiled control loops (`jittable`).

Quaternions are [w, x, y, z] and rotate body FRD vectors into NED.
"""

from __future__ import annotations

import math

from mavfleet.autopilot.jit import jittable

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

NAN = float("nan")
GRAVITY = 9.80665  # m/s^2, standard gravity: the one definition every floor uses


@jittable
def clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


@jittable
def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@jittable
def norm3(v: Vec3) -> float:
    return math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


# Veltkamp's splitter for doubles, 2**27 + 1: x * T27 splits x into two halves whose products are exact
_T27 = 134217729.0


@jittable
def hypot(x: float, y: float) -> float:
    """sqrt(x*x + y*y) without overflow, as CPython 3.11's math.hypot computes it (vector_norm in
    Modules/mathmodule.c, followed line by line): the squares split exactly (Veltkamp), summed with
    compensation, the root corrected once. Compiled code needs it: numba's own math.hypot differs from
    CPython's in the last bit for 0.56 % of random pairs; this one gives CPython 3.11's result bit for bit
    (tested), on any Python."""
    x, y = abs(x), abs(y)
    big = 0.0  # the largest, NaN passed over: an infinity wins over a NaN
    if x > big:
        big = x
    if y > big:
        big = y
    if math.isinf(big):
        return big
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if big == 0.0:
        return big
    max_e = math.frexp(big)[1]
    csum = 1.0
    frac1 = frac2 = frac3 = 0.0
    if max_e < -1023:  # a subnormal largest: divide by it (scaling by 2**-max_e would overflow)
        for v in (x, y):
            v = v / big
            v = v * v
            old = csum
            csum += v
            frac1 += (old - csum) + v
        return big * math.sqrt(csum - 1.0 + frac1)
    scale = math.ldexp(1.0, -max_e)
    for v in (x, y):
        v *= scale  # lossless
        t = v * _T27
        hi = t - (t - v)
        lo = v - hi
        v = hi * hi
        old = csum
        csum += v
        frac1 += (old - csum) + v
        v = 2.0 * hi * lo
        old = csum
        csum += v
        frac2 += (old - csum) + v
        frac3 += lo * lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2 + frac3))
    t = h * _T27
    hi = t - (t - h)
    lo = h - hi
    v = -hi * hi
    old = csum
    csum += v
    frac1 += (old - csum) + v
    v = -2.0 * hi * lo
    old = csum
    csum += v
    frac2 += (old - csum) + v
    v = -lo * lo
    old = csum
    csum += v
    frac3 += (old - csum) + v
    v = csum - 1.0 + (frac1 + frac2 + frac3)
    return (h + v / (2.0 * h)) / scale


@jittable
def cross(a: Vec3, b: Vec3) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@jittable
def quat_mul(a: Quat, b: Quat) -> Quat:
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
    )


@jittable
def quat_conj(q: Quat) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


@jittable
def quat_normalize(q: Quat) -> Quat:
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


@jittable
def rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate body vector v into NED by q."""
    w, x, y, z = q
    vx, vy, vz = v
    return (
        (1 - 2 * (y * y + z * z)) * vx + 2 * (x * y - w * z) * vy + 2 * (x * z + w * y) * vz,
        2 * (x * y + w * z) * vx + (1 - 2 * (x * x + z * z)) * vy + 2 * (y * z - w * x) * vz,
        2 * (x * z - w * y) * vx + 2 * (y * z + w * x) * vy + (1 - 2 * (x * x + y * y)) * vz,
    )


@jittable
def rotate_inv(q: Quat, v: Vec3) -> Vec3:
    """Rotate NED vector v into the body frame of q."""
    return rotate(quat_conj(q), v)


@jittable
def body_z(q: Quat) -> Vec3:
    """Body z axis expressed in NED (third column of the rotation matrix)."""
    w, x, y, z = q
    return (2 * (x * z + w * y), 2 * (y * z - w * x), 1 - 2 * (x * x + y * y))


@jittable
def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    cr, sr = math.cos(roll * 0.5), math.sin(roll * 0.5)
    cp, sp = math.cos(pitch * 0.5), math.sin(pitch * 0.5)
    cy, sy = math.cos(yaw * 0.5), math.sin(yaw * 0.5)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


@jittable
def euler_from_quat(q: Quat) -> Vec3:
    """Roll, pitch, yaw (rad, ZYX order)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(clamp(2 * (w * y - z * x), -1.0, 1.0))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return (roll, pitch, yaw)


@jittable
def yaw_from_quat(q: Quat) -> float:
    w, x, y, z = q
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


@jittable
def quat_between(u: Vec3, v: Vec3) -> Quat:
    """Shortest rotation taking unit vector u onto unit vector v."""
    c = cross(u, v)
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if d < -0.999999:  # opposite: any perpendicular axis
        axis = cross(u, (1.0, 0.0, 0.0)) if abs(u[0]) < 0.9 else cross(u, (0.0, 1.0, 0.0))
        n = norm3(axis)
        return (0.0, axis[0] / n, axis[1] / n, axis[2] / n)
    return quat_normalize((1.0 + d, c[0], c[1], c[2]))


@jittable
def quat_from_body_z_yaw(z_b: Vec3, yaw: float) -> Quat:
    """Attitude whose body z axis is z_b (unit, NED) and whose heading is yaw, as PX4's bodyzToAttitude."""
    y_c = (-math.sin(yaw), math.cos(yaw), 0.0)
    x_b = cross(y_c, z_b)
    n = norm3(x_b)
    if n < 1e-6:
        x_b = (1.0, 0.0, 0.0)
    else:
        x_b = (x_b[0] / n, x_b[1] / n, x_b[2] / n)
    y_b = cross(z_b, x_b)
    return quat_from_matrix(((x_b[0], y_b[0], z_b[0]), (x_b[1], y_b[1], z_b[1]), (x_b[2], y_b[2], z_b[2])))


@jittable
def quat_from_matrix(m: tuple[Vec3, Vec3, Vec3]) -> Quat:
    tr = m[0][0] + m[1][1] + m[2][2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        return (0.25 * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s)
    if m[0][0] > m[1][1] and m[0][0] > m[2][2]:
        s = math.sqrt(1.0 + m[0][0] - m[1][1] - m[2][2]) * 2
        return ((m[2][1] - m[1][2]) / s, 0.25 * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s)
    if m[1][1] > m[2][2]:
        s = math.sqrt(1.0 + m[1][1] - m[0][0] - m[2][2]) * 2
        return ((m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, 0.25 * s, (m[1][2] + m[2][1]) / s)
    s = math.sqrt(1.0 + m[2][2] - m[0][0] - m[1][1]) * 2
    return ((m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, 0.25 * s)
