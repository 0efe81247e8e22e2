"""The target shape of the default head: a smooth parametric map X(u, v) on the 18 x 4 torus.

The map is what :func:`lw_usd.face.build.build_default_head` fits with the hierarchical
B-spline fitter. It is built in four pieces that share one parameterization:

* **Rings around the mouth** (outer skin, ``0 <= v <= V_RIM``). The mouth slit is the focal
  segment of elliptic coordinates ``w = a cosh(mu + i nu)`` with ``nu = pi/2 - 2 pi u / 18``;
  a Moebius map ``zeta = zeta_n w / (w + zeta_n)`` sends the far rings onto small circles
  around the neck, and an inverse stereographic projection turns ``zeta`` into a direction
  ``d`` from the head centre ``O``. All three maps are conformal, so the rings (``v`` =
  const) grow from the lips over the face and the head and close around the neck. The
  Moebius map bends the slit towards the neck pole (the mouth's corners 0.4 cm below its
  middle, a frown at rest); the rings near the mouth have that bend taken out.
* **Radial head**: the skin point on the ray ``O + t d`` is the soft union (log-sum-exp of
  ray exit distances) of oriented ellipsoids for cranium, face, jaw, chin, cheeks, brow
  ridge, nose, lips and ears, minus the orbits, plus the eyelid covers and a neck cylinder.
* **Eyes**: inside each lid aperture the skin is folded back into a pocket that wraps the
  eyeball (lid margin on the eyeball, socket lining behind it).
* **Inner tube** (``V_RIM < v < 4``): the neck base is cut flat, the surface runs up a throat
  tube, bends forward into the mouth cavity (hard palate above, tongue below) and returns
  to the inner side of the lips, which meet the outer lips at the contact line ``v = 0``.

Conventions: Y up, face looks down +Z, character's left is +X, centimetres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "NU",
    "NV",
    "V_RIM",
    "EYE_RADIUS",
    "EYE_CENTERS",
    "EYE_UV",
    "APERTURE",
    "LID_THICKNESS",
    "SOCKET_GAP",
    "NECK_BASE_Y",
    "HEAD_CENTER",
    "Ellipsoid",
    "sample_target",
    "sample_target_pair",
    "eye_region_weight",
    "target_grid",
    "smoothstep",
]

NU, NV = 18, 4
#: v of the neck base rim (end of the outer skin)
V_RIM = 3.0
#: eyeball radius, cm
EYE_RADIUS = 1.2
#: eyeball centres (left, right), cm
EYE_CENTERS = np.array([[3.2, 6.2, 7.3], [-3.2, 6.2, 7.3]])
#: centre of the radial projection (on the neck axis), cm
HEAD_CENTER = np.array([0.0, 2.0, -1.5])
#: y of the neck base, cm
NECK_BASE_Y = -12.5

_NECK_AXIS = np.array([0.0, -1.0, 0.04]) / np.linalg.norm([0.0, -1.0, 0.04])
_MOUTH = np.array([0.0, 0.0, 9.0])
_A_W = 0.118  # half-width of the mouth slit in the stereographic plane
_MU0 = 0.012  # ring of the lip contact line (tiny gap between the lips)
_LEVEL_REACH = 1.0  # ring (mu) from which the slit's bend is left in (see _directions)
_SILHOUETTE = 0.5  # smoothing of primitive silhouettes, cm
#: eyelid thickness over the eyeball, cm
LID_THICKNESS = 0.5
#: gap between the eyeball and the socket lining, cm
SOCKET_GAP = 0.16
#: (u, v) of the front of the left eye on the target (the right one is mirrored in u)
EYE_UV = (0.906, 1.344)
_MAG_SCALE = (0.45, 0.22)  # param half-size of the eye region
_MAG_MIN = 0.3  # param scale at the eye centre (magnification 1 / _MAG_MIN)
_MAG_REACH = 2.0  # the magnifier ends at this many half-sizes
#: lid aperture in eye angles, degrees: centre (horizontal, vertical), half widths
#: (horizontal, upper, lower)
APERTURE = (4.0, 3.0, 56.0, 23.0, 16.0)
_SOCKET_WIDEN = 0.45  # extra socket radius behind the eyeball, cm
_MARGIN = 0.14  # width of the rounded lid margin, in aperture radii


@dataclass(frozen=True)
class Ellipsoid:
    """An oriented ellipsoid primitive.

    Parameters
    ----------
    center : (3,) float64, cm
    radii : (3,) float64, cm      semi-axes along the rotated x, y, z axes
    angles : (3,) float64, deg    rotation about X (pitch), then Y (yaw), then Z (roll)
    """

    center: tuple[float, float, float]
    radii: tuple[float, float, float]
    angles: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def rotation(self) -> np.ndarray:
        """(3, 3) float64 rotation taking local axes to world axes."""
        ax, ay, az = np.radians(self.angles)
        rx = np.array([[1, 0, 0], [0, np.cos(ax), -np.sin(ax)], [0, np.sin(ax), np.cos(ax)]])
        ry = np.array([[np.cos(ay), 0, np.sin(ay)], [0, 1, 0], [-np.sin(ay), 0, np.cos(ay)]])
        rz = np.array([[np.cos(az), -np.sin(az), 0], [np.sin(az), np.cos(az), 0], [0, 0, 1]])
        return rz @ ry @ rx


def _mirror(e: Ellipsoid) -> Ellipsoid:
    c, a = e.center, e.angles
    return Ellipsoid((-c[0], c[1], c[2]), e.radii, (a[0], -a[1], -a[2]))


def _pair(e: Ellipsoid) -> list[Ellipsoid]:
    return [e, _mirror(e)]


# --- the primitives (left-side ones are mirrored) ---------------------------------------
_BASE = [
    Ellipsoid((0.0, 7.2, -1.4), (7.3, 10.2, 9.6)),  # cranium
    Ellipsoid((0.0, 3.6, 1.0), (6.5, 7.4, 8.2), (-6, 0, 0)),  # midface
    Ellipsoid((0.0, -0.9, 2.2), (5.2, 4.6, 6.4), (14, 0, 0)),  # lower face / jaw block
    Ellipsoid((0.0, -3.4, 5.6), (2.9, 2.4, 3.5), (10, 0, 0)),  # chin
    *_pair(Ellipsoid((3.9, 3.9, 3.6), (2.7, 2.3, 3.8), (0, 25, 0))),  # cheekbones
    *_pair(Ellipsoid((2.9, 1.4, 4.0), (3.0, 3.3, 4.0), (0, 20, 0))),  # cheeks
]
_BROW = [
    *_pair(Ellipsoid((3.0, 8.5, 5.8), (3.1, 1.7, 3.7), (0, 16, -8))),  # brow ridge
    Ellipsoid((0.0, 8.0, 6.4), (2.4, 2.1, 3.5)),  # glabella
]
_NOSE = [
    Ellipsoid((0.0, 5.8, 9.2), (0.95, 3.0, 1.8), (-26, 0, 0)),  # nose bridge / dorsum
    Ellipsoid((0.0, 3.9, 11.2), (1.05, 1.0, 1.3)),  # nose tip
    *_pair(Ellipsoid((1.1, 3.4, 9.9), (0.95, 0.8, 1.2), (0, 22, 0))),  # alae
]
_PHILTRUM = [Ellipsoid((0.0, 2.1, 8.0), (1.3, 1.6, 1.2), (-10, 0, 0))]
_EARS = _pair(Ellipsoid((6.8, 4.2, -1.4), (1.0, 3.0, 1.9), (0, 0, -6)))
_LIPS = [
    Ellipsoid((0.0, 1.0, 8.2), (2.5, 0.85, 1.2)),  # upper lip
    Ellipsoid((0.0, -0.95, 8.05), (2.3, 0.9, 1.2)),  # lower lip
]
_ORBITS = _pair(Ellipsoid((3.3, 6.3, 9.0), (1.9, 1.35, 1.3), (0, 15, 0)))
_EYE_COVERS = [
    Ellipsoid(tuple(c), (EYE_RADIUS + LID_THICKNESS,) * 3) for c in EYE_CENTERS
]
_NECK_RADII = (5.4, 5.0)  # (x, z) of the neck cylinder, cm
# the throat tube, the mouth cavity and the lips, cm
_THROAT_Z = -1.0
_THROAT_R = 2.6  # wide: a thin tube pinches at the coarse levels (docs/head.md)
_CAVITY_Y = 0.05
_CAVITY_HALF_WIDTH = 2.95
_PALATE_HEIGHT = 1.9  # above the cavity axis, cm
_FLOOR_DEPTH = 1.95  # sulcus beside the tongue, below the axis, cm
_TONGUE_TOP = 0.5  # top of the tongue below the axis, cm


def _ray_ellipsoid(o: np.ndarray, d: np.ndarray, e: Ellipsoid) -> tuple[np.ndarray, np.ndarray]:
    """Entry and exit distances of rays ``o + t d`` (n, 3) through ``e``.

    The half chord goes through a smooth odd square root, so a ray that misses gets a smooth
    continuation beyond the silhouette and soft unions of primitives have no creases.
    """
    rot = e.rotation()
    s = 1.0 / np.asarray(e.radii)
    lo = ((o - np.asarray(e.center)) @ rot) * s
    ld = (d @ rot) * s
    a = np.einsum("ij,ij->i", ld, ld)
    b = np.einsum("ij,ij->i", lo, ld)
    c = np.einsum("ij,ij->i", lo, lo) - 1.0
    disc = b * b - a * c
    # squared half chord (cm^2, negative on a miss) through a smooth odd square root:
    # sqrt on long chords, finite slope at the silhouette, falling away beyond it
    h2 = disc / (a * a)
    half = h2 / np.sqrt(np.abs(h2) + _SILHOUETTE**2)
    t_mid = -b / a
    # entries (used to carve cavities) leave a miss quickly, so they never carve behind it
    t_in = t_mid - half * np.where(h2 < 0, 4.0, 1.0) + 100.0 * smoothstep(-t_mid / 3.0)
    return t_in, t_mid + half


def _soft_max(values: list[np.ndarray], k: float) -> np.ndarray:
    stack = np.stack(values)
    m = np.nanmax(stack, axis=0)
    e = np.where(np.isnan(stack), 0.0, np.exp((stack - m) / k))
    return m + k * np.log(e.sum(axis=0))


def _soft_min(a: np.ndarray, b: np.ndarray, k: float) -> np.ndarray:
    bb = np.minimum(b, a + 4 * k)
    m = np.minimum(a, bb)
    return m - k * np.log(np.exp(-(a - m) / k) + np.exp(-(bb - m) / k))


def _frame() -> tuple[np.ndarray, np.ndarray, np.ndarray, complex]:
    """Stereographic frame: (ex, ey, m) and the neck pole ``zeta_n``."""
    m = _MOUTH - HEAD_CENTER
    m /= np.linalg.norm(m)
    ex = np.array([1.0, 0.0, 0.0])
    ey = np.cross(m, ex)
    n = _NECK_AXIS
    half = 0.5 * np.arccos(np.clip(n @ m, -1, 1))
    zn = complex(0.0, -np.tan(half) * np.sign(-(n @ ey)))
    return ex, ey, m, zn


_MU_KNOTS_V = np.array([0.0, 0.06, 0.2, 0.4, 0.7, 1.0, 1.3, 1.6, 1.9, 2.15, 2.4, 2.7, V_RIM])
_MU_KNOTS = np.array([_MU0, 0.018, 0.16, 0.45, 0.82, 1.12, 1.4, 1.66, 1.9, 2.2, 2.7, 3.4, 4.3])
_INTERPOLANTS: dict = {}


def _interpolant(name: str, knots: np.ndarray, values: np.ndarray):
    """A monotone cubic interpolant, built on first use (importing scipy.interpolate costs
    ~0.35 s that a process not building a head should not pay)."""
    f = _INTERPOLANTS.get(name)
    if f is None:
        from scipy.interpolate import PchipInterpolator

        f = _INTERPOLANTS[name] = PchipInterpolator(knots, values)
    return f


def _mu_of_v(v):
    return _interpolant("mu", _MU_KNOTS_V, _MU_KNOTS)(v)


def _directions(u: np.ndarray, mu: np.ndarray) -> np.ndarray:
    """Unit directions (n, 3) from the head centre for ring ``mu`` at ``u``."""
    ex, ey, m, zn = _frame()
    nu = 0.5 * np.pi - 2.0 * np.pi * u / NU
    w = _A_W * np.cosh(mu + 1j * nu)
    den = w + zn
    den = np.where(np.abs(den) < 1e-9, 1e-9, den)
    z = zn * w / den
    # the Moebius map bends the slit (mu = 0) towards the neck pole, so the mouth's corners
    # would sit lower than its middle, a frown at rest: take the slit's bend out of the rings
    # near the mouth, fading to the plain map by mu = _LEVEL_REACH
    w0 = _A_W * np.cos(nu)
    bend = (zn * w0 / (w0 + zn)).imag
    z = z - 1j * (bend * (1.0 - smoothstep(mu / _LEVEL_REACH)))
    r2 = np.abs(z) ** 2
    big = r2 > 1e8
    zx, zy = z.real, z.imag
    d = (2 * zx[:, None] * ex + 2 * zy[:, None] * ey + (1 - r2)[:, None] * m) / (1 + r2)[:, None]
    d[big] = -m
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _ray_neck(o: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Exit distance of rays from the neck axis through the elliptic neck cylinder."""
    n = _NECK_AXIS
    ax = np.array([1.0, 0.0, 0.0])
    az = np.cross(ax, n)
    rel = o - HEAD_CENTER
    p = np.stack([rel @ ax / _NECK_RADII[0], rel @ az / _NECK_RADII[1]], axis=1)
    q = np.stack([d @ ax / _NECK_RADII[0], d @ az / _NECK_RADII[1]], axis=1)
    a = np.einsum("ij,ij->i", q, q)
    b = np.einsum("ij,ij->i", p, q)
    c = np.einsum("ij,ij->i", p, p) - 1.0
    t = (-b + np.sqrt(np.maximum(b * b - a * c, 0.0))) / np.maximum(a, 1e-12)
    # fade the cylinder out smoothly above the jaw (no cap, no seam)
    dn = d @ n
    fade = 12.0 * smoothstep((0.8 - dn) / 0.45) + 60.0 * smoothstep((0.35 - dn) / 0.3)
    return np.minimum(t, 60.0) - fade


_V_NECK = 2.7


def smoothstep(x: np.ndarray) -> np.ndarray:
    """0 below 0, 1 above 1, ``3 x^2 - 2 x^3`` between (C1)."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def _magnify(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Give the eyes more parameter room: a smooth radial warp around each eye's (u, v)."""
    u = u.copy()
    v = v.copy()
    for eu in (EYE_UV[0], NU - EYE_UV[0]):
        du = (np.mod(u - eu + 0.5 * NU, NU) - 0.5 * NU) / _MAG_SCALE[0]
        dv = (v - EYE_UV[1]) / _MAG_SCALE[1]
        rho = np.hypot(du, dv)
        f = _MAG_MIN + (1.0 - _MAG_MIN) * smoothstep(rho / _MAG_REACH)
        near = rho < _MAG_REACH
        u[near] = eu + du[near] * f[near] * _MAG_SCALE[0]
        v[near] = EYE_UV[1] + dv[near] * f[near] * _MAG_SCALE[1]
    return np.mod(u, NU), v


def _eyes(x: np.ndarray) -> np.ndarray:
    """Open the lids: inside each aperture fold the skin back into a socket round the eyeball."""
    h0, v0, ah, av_up, av_dn = np.radians(APERTURE)
    back = np.array([0.0, 0.0, -1.0])
    r_pocket = EYE_RADIUS + SOCKET_GAP
    for side, c in zip((1.0, -1.0), EYE_CENTERS):
        e = x - c
        dist = np.linalg.norm(e, axis=1)
        near = (dist < EYE_RADIUS + 1.2) & (e[:, 2] > -0.5)
        if not near.any():
            continue
        en = e[near] / dist[near, None]
        th = np.arctan2(side * en[:, 0], en[:, 2])
        tv = np.arcsin(np.clip(en[:, 1], -1, 1))
        qv = (tv - v0) / np.where(tv > v0, av_up, av_dn)
        qh = (th - h0) / ah
        rho = np.hypot(qh, qv)
        out = x[near].copy()
        # rounded lid margin: from the lid surface down onto the eyeball
        rim = (rho >= 1.0) & (rho < 1.0 + _MARGIN)
        t = np.sin(0.5 * np.pi * (rho[rim] - 1.0) / _MARGIN)
        rad = r_pocket + (dist[near][rim] - r_pocket) * t
        out[rim] = c + en[rim] * rad[:, None]
        # socket lining: from the margin under the lids round the back of the eyeball
        ins = rho < 1.0
        rr = np.maximum(rho[ins], 1e-6)
        thm = h0 + (th[ins] - h0) / rr
        tvm = v0 + (tv[ins] - v0) / rr
        m = np.stack([side * np.sin(thm) * np.cos(tvm), np.sin(tvm), np.cos(thm) * np.cos(tvm)], 1)
        om = np.arccos(np.clip(m @ back, -1.0, 1.0))
        sfrac = 1.0 - rho[ins]
        a = np.sin((1.0 - sfrac) * om) / np.sin(om)
        b = np.sin(sfrac * om) / np.sin(om)
        dirs = a[:, None] * m + b[:, None] * back
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        # the socket widens behind the eyeball (room for the fit, no contact with the eye)
        out[ins] = c + dirs * (r_pocket + _SOCKET_WIDEN * smoothstep(sfrac))[:, None]
        x[near] = out
    return x


def _outer(u: np.ndarray, v: np.ndarray, neck: bool = True, detail: bool = True) -> np.ndarray:
    """Outer skin points (n, 3) for 0 <= v <= V_RIM (``detail``: open the eyelids)."""
    u, v = _magnify(u, v)
    mu = _mu_of_v(np.clip(v, 0.0, V_RIM))
    d = _directions(u, mu)
    o = np.broadcast_to(HEAD_CENTER, d.shape)
    exits = [_ray_ellipsoid(o, d, e)[1] for e in _BASE]
    exits.append(_ray_neck(o, d))
    r = _soft_max(exits, 1.4)
    for group, k in ((_BROW, 0.9), (_PHILTRUM, 0.7), (_NOSE, 0.45), (_EARS, 0.4), (_LIPS, 0.35)):
        r = _soft_max([r] + [_ray_ellipsoid(o, d, e)[1] for e in group], k)
    for e in _ORBITS:
        r = _soft_min(r, _ray_ellipsoid(o, d, e)[0], 0.4)
    r = _soft_max([r] + [_ray_ellipsoid(o, d, e)[1] for e in _EYE_COVERS], 0.3)
    # lips: push the contact strip inward along the ray
    nu = 0.5 * np.pi - 2.0 * np.pi * u / NU
    depth = 0.55 * (0.35 + 0.65 * np.sin(nu) ** 2)
    push = depth * smoothstep(1.0 - v / 0.14)
    x = o + (r - push)[:, None] * d
    if detail:
        x = _eyes(x)
    # neck: slide the points along the neck axis onto a planar base rim
    low = v > _V_NECK
    if neck and low.any():
        xa = _outer(u[low], np.full(int(low.sum()), _V_NECK), neck=False, detail=False)
        ha = (xa - HEAD_CENTER) @ _NECK_AXIS
        h = (x[low] - HEAD_CENTER) @ _NECK_AXIS
        h_rim = (HEAD_CENTER[1] - NECK_BASE_Y) / -_NECK_AXIS[1]
        b = np.clip((v[low] - _V_NECK) / (V_RIM - _V_NECK), 0.0, 1.0)
        want = ha + (h_rim - ha) * b
        x[low] += (smoothstep(b / 0.3) * (want - h))[:, None] * _NECK_AXIS
    return x


def sample_target(uv: np.ndarray, *, detail: bool = True) -> np.ndarray:
    """The target skin points at surface parameters ``uv``.

    Parameters
    ----------
    uv : (n, 2) float64
        (u, v) in level-0 patch units; any real values (periodic 18 x 4).
    detail : bool
        False gives the smoother shape the coarse levels are fitted to: lids closed over
        the eyeballs instead of open apertures with sockets.

    Returns
    -------
    points : (n, 3) float64, cm
    """
    uv = np.asarray(uv, dtype=np.float64)
    u = np.mod(uv[:, 0], NU)
    v = np.mod(uv[:, 1], NV)
    out = np.empty((uv.shape[0], 3))
    outer = v <= V_RIM
    out[outer] = _outer(u[outer], v[outer], detail=detail)
    inner = ~outer
    if inner.any():
        out[inner] = _inner(u[inner], v[inner])
    return out


# inner tube: v of the end of the neck-base cut, throat axis and cavity, cm
_V_CUT = 3.2
_CORNER_R = 4.2
_TUBE_V = np.array([_V_CUT, 3.45, 3.6, 3.72, 3.8, 4.0])
_TUBE_S = np.array([0.0, 0.45, 0.62, 0.74, 0.8, 1.0])


def _tube_of_v(v):
    return _interpolant("tube", _TUBE_V, _TUBE_S)(v)


def _axis(s: np.ndarray, z_lip: float) -> tuple[np.ndarray, np.ndarray]:
    """Throat/cavity axis at arclength fraction ``s`` (0 neck base .. 1 lips).

    Returns points (n, 3) and the angle ``phi`` of the tangent in the sagittal plane
    (0 = up the throat, pi/2 = forward through the mouth).
    """
    y0, yc, zt, rc = NECK_BASE_Y, _CAVITY_Y, _THROAT_Z, _CORNER_R
    l1 = yc - rc - y0
    l2 = 0.5 * np.pi * rc
    l3 = z_lip - zt - rc
    length = s * (l1 + l2 + l3)
    p = np.zeros((len(s), 3))
    phi = np.zeros(len(s))
    a = length <= l1
    p[a] = np.stack([0 * length[a], y0 + length[a], zt + 0 * length[a]], 1)
    b = (length > l1) & (length <= l1 + l2)
    ang = (length[b] - l1) / rc
    p[b] = np.stack([0 * ang, yc - rc + rc * np.sin(ang), zt + rc - rc * np.cos(ang)], 1)
    phi[b] = ang
    c = length > l1 + l2
    q = length[c] - l1 - l2
    p[c] = np.stack([0 * q, yc + 0 * q, zt + rc + q], 1)
    phi[c] = 0.5 * np.pi
    return p, phi


def _section(alpha: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cross-section offsets (along E1 = back/up, along E2 = +X), cm, at tube fraction s."""
    sa, ca = np.sin(alpha), np.cos(alpha)
    # throat: circle; cavity: squarish, palate above, tongue below
    cav = smoothstep((s - 0.55) / 0.2)
    w = _THROAT_R + (_CAVITY_HALF_WIDTH - _THROAT_R) * cav
    top = _THROAT_R + (_PALATE_HEIGHT - _THROAT_R) * cav
    bot = _THROAT_R + (_FLOOR_DEPTH - _THROAT_R) * cav
    ex = 2.0 / (2.0 + 1.2 * cav)
    c2 = w * np.sign(sa) * np.abs(sa) ** ex
    cc = np.abs(ca) ** ex
    # the tongue rises behind the lower incisors, leaving room for them at the front
    body = cav * (1.0 - smoothstep((s - 0.7) / 0.12))
    tongue = 1.0 - (1.0 - _TONGUE_TOP / _FLOOR_DEPTH) * body * np.abs(ca) ** 4
    c1 = np.where(ca >= 0, top * cc, -bot * cc * tongue)
    return c1, c2


_S_LIP = 0.8  # tube fraction where the inner lips begin
_BASE_DROP = 2.0  # the neck base is rounded this far below the rim, cm
_LIP_DEPTH = 1.9  # depth of the inner lips, contact line to cavity ring, cm


def _tube(u: np.ndarray, s: np.ndarray, theta: np.ndarray, d_alpha: np.ndarray,
          z_end: float) -> np.ndarray:
    """Points of the throat/cavity tube at fraction ``s`` in [0, _S_LIP] of its axis."""
    alpha = theta + d_alpha * (1.0 - smoothstep((s - 0.3) / 0.3))
    axis, phi = _axis(s / _S_LIP, z_end)
    e1 = np.stack([0 * phi, np.sin(phi), -np.cos(phi)], 1)
    e2 = np.array([1.0, 0.0, 0.0])
    c1, c2 = _section(alpha, s)
    tube = axis + c1[:, None] * e1 + c2[:, None] * e2
    tube[:, 2] -= 0.1 * c2**2 * smoothstep((s - 0.6) / 0.2)  # dental arch: sides curve back
    return tube


def _inner(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Inner surface points (n, 3) for V_RIM < v < 4 (neck base, throat, mouth)."""
    theta = 2.0 * np.pi * u / NU
    rim = _outer(u, np.full_like(u, V_RIM), detail=False)
    # azimuth of the rim around the throat axis, measured from -Z (back) towards +X
    a_rim = np.arctan2(rim[:, 0], -(rim[:, 2] - _THROAT_Z))
    d_alpha = np.angle(np.exp(1j * (a_rim - theta)))
    z_end = float(_outer(np.zeros(1), np.zeros(1), detail=False)[0, 2]) - _LIP_DEPTH
    s = _tube_of_v(np.clip(v, _V_CUT, NV))
    out = _tube(u, np.minimum(s, _S_LIP), theta, d_alpha, z_end)
    # inner lips: from the cavity ring at _S_LIP to the contact line, opening fast
    lips = s > _S_LIP
    if lips.any():
        lip = _outer(u[lips], np.zeros(int(lips.sum())), detail=False)
        ring = out[lips]
        q = (1.0 - s[lips]) / (1.0 - _S_LIP)
        g = smoothstep(q)
        pts = lip.copy()
        pts[:, :2] += g[:, None] * (ring[:, :2] - lip[:, :2])
        pts[:, 2] += q * (ring[:, 2] - lip[:, 2])
        out[lips] = pts
    # neck base cut: from the rim straight in to the bottom of the throat tube
    cut = v < _V_CUT
    if cut.any():
        t = (v[cut] - V_RIM) / (_V_CUT - V_RIM)
        out[cut] = rim[cut] + smoothstep(t)[:, None] * (out[cut] - rim[cut])
        out[cut, 1] -= _BASE_DROP * np.sin(np.pi * t)
    return out


def eye_region_weight(uv: np.ndarray) -> np.ndarray:
    """1 inside the eyes' magnified parameter regions, 0 outside, smooth between: (n,)."""
    uv = np.asarray(uv, dtype=np.float64)
    out = np.zeros(len(uv))
    for eu in (EYE_UV[0], NU - EYE_UV[0]):
        du = (np.mod(uv[:, 0] - eu + 0.5 * NU, NU) - 0.5 * NU) / _MAG_SCALE[0]
        dv = (uv[:, 1] - EYE_UV[1]) / _MAG_SCALE[1]
        out = np.maximum(out, 1.0 - smoothstep((np.hypot(du, dv) - 1.0) / 1.0))
    return out


def sample_target_pair(uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(sample_target(uv), sample_target(uv, detail=False))`` for the price of one."""
    coarse = sample_target(uv, detail=False)
    fine = coarse.copy()
    v = np.mod(np.asarray(uv, dtype=np.float64)[:, 1], NV)
    outer = v <= V_RIM
    fine[outer] = _eyes(fine[outer])
    return fine, coarse


def target_grid(nu: int, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """Sample the target on a regular (nu, nv) grid: returns (uv (nu, nv, 2), points)."""
    uu, vv = np.meshgrid(np.arange(nu) * NU / nu, np.arange(nv) * NV / nv, indexing="ij")
    uv = np.stack([uu, vv], axis=-1)
    return uv, sample_target(uv.reshape(-1, 2)).reshape(nu, nv, 3)
