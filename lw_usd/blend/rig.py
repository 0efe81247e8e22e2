"""Build a blend-shape rig of a head: shapes, skin binding, animation weights, correctives.

:func:`build_rig` is the numerical core of ``lw blendshapes`` (numpy/scipy only): it bakes the
shapes of a set from the exact head (:mod:`.shapes`), fits the skin's neck weights
(:mod:`.skel`), derives the animation's weights (the activations themselves for the muscles
set, else a bounded least-squares solve of the exact bake, :mod:`.solve`), adds correctives
(:mod:`.correct`) and measures the reconstruction error against the exact bake.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from lw_usd.blend.correct import (
    DEFAULT_BUDGET,
    PROFILE,
    corrective_weights,
    fit_correctives,
    shape_overlap,
)
from lw_usd.blend.sets import JAW_DEGREES, SETS, Recipe, make_recipes
from lw_usd.blend.shapes import (
    Shape,
    bake_shapes,
    coefficient_matrix,
    deform,
    offset_matrix,
)
from lw_usd.blend.skel import (
    FIT_POSES,
    fit_neck_weights,
    joint_local_transforms,
    skin_points,
    skinning_transforms,
    unpose_points,
)
from lw_usd.blend.solve import WeightSolver, solve_weights, support_points
from lw_usd.errors import UsageError

__all__ = ["BlendRig", "RigOptions", "build_rig", "rig_points", "fit_sample", "DEFAULT_TOLERANCE",
           "FIT_FRAMES"]

#: default reconstruction tolerance, cm
DEFAULT_TOLERANCE = 0.05
BLOCK = 24
#: most frames the correctives are fitted to at once: a longer take is fitted to a sample of
#: this many (:func:`fit_sample`), so memory stays bounded (~0.9 MB a frame of the sample for
#: the default head)
FIT_FRAMES = 1200
#: most fits of a long take's correctives: a fit whose rig misses the tolerance on frames
#: outside its sample is done again with those frames in the sample
FIT_ROUNDS = 3
#: two shapes may drive a corrective together when they move a common point by more than this
#: fraction of the tolerance
OVERLAP_EPS = 0.1


@dataclass(frozen=True)
class RigOptions:
    """Choices of ``lw blendshapes``.

    set_name : one of SETS; inbetweens : "auto" or int; correctives : "auto" or "off";
    tolerance : cm; names : naming style; budget : most correctives;
    smoothing : temporal smoothing of solved weights; samples_per_patch : tessellation;
    jaw_triples : also offer correctives driven by ``w_i * w_j * w_jawOpen``;
    corrective_inbetweens : "auto" (the response profile of :mod:`.correct`) or 0 (linear
    correctives, for importers that read no inbetweens)
    fit_frames : most frames fitted at once (a longer take: a sample of them, the errors
    still measured on every frame)
    """

    set_name: str = "muscles"
    inbetweens: str | int = "auto"
    correctives: str = "auto"
    tolerance: float = DEFAULT_TOLERANCE
    names: str = "apple"
    budget: int = DEFAULT_BUDGET
    smoothing: float = 0.0
    samples_per_patch: int | None = None
    jaw_triples: bool = True
    corrective_inbetweens: str | int = "auto"
    fit_frames: int = FIT_FRAMES


@dataclass(frozen=True)
class BlendRig:
    """Everything the UsdSkel writer needs (numpy only).

    Attributes
    ----------
    head : Head                        (bones, parts, name)
    neutral : (n, 3) float32, cm; normals : (n, 3) float32
    face_vertex_counts, face_vertex_indices : int32; st : (n, 2) float32
    neck_weights : (n,) float64        skin influence of the neck joint (root gets 1 - w)
    shapes : tuple of Shape            set shapes, then correctives
    frames : (F,) float64; fps : float
    weights : (F, S) float32           blend-shape weights per frame (correctives: products)
    jaw, neck, gaze : (F,), (F, 3), (F, 2) degrees   joint animation
    jaw_degrees : float                the jaw opening of ``jawOpen`` at weight 1
    info : dict                        provenance (set, tolerance, ...)
    """

    head: object = field(repr=False)
    neutral: np.ndarray = field(repr=False)
    normals: np.ndarray = field(repr=False)
    face_vertex_counts: np.ndarray = field(repr=False)
    face_vertex_indices: np.ndarray = field(repr=False)
    st: np.ndarray = field(repr=False)
    neck_weights: np.ndarray = field(repr=False)
    shapes: tuple[Shape, ...] = field(repr=False)
    frames: np.ndarray = field(repr=False)
    fps: float
    weights: np.ndarray = field(repr=False)
    jaw: np.ndarray = field(repr=False)
    neck: np.ndarray = field(repr=False)
    gaze: np.ndarray = field(repr=False)
    jaw_degrees: float
    info: dict = field(default_factory=dict, repr=False)

    @property
    def shape_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.shapes)


def rig_points(rig: BlendRig, weights: np.ndarray | None = None, *, frames=None,
               points: np.ndarray | None = None) -> np.ndarray:
    """The rig's posed skin ``(F, n, 3)`` float64 (blend shapes, then skinning).

    ``weights`` default the rig's animation (``frames``: indices into it); ``points``
    restricts to those point indices.
    """
    sel = slice(None) if frames is None else np.asarray(frames)
    w = rig.weights[sel] if weights is None else np.atleast_2d(weights)
    rest = deform(rig.neutral, rig.shapes, w, points=points)
    pose = joint_local_transforms(rig.head.bones, np.atleast_1d(rig.jaw[sel]),
                                  np.atleast_2d(rig.neck[sel]), np.atleast_2d(rig.gaze[sel]))
    xf = skinning_transforms(rig.head.bones, pose)
    nw = rig.neck_weights if points is None else rig.neck_weights[points]
    return skin_points(rest, nw, xf)


NECK_AXES = ("Pitch", "Yaw", "Roll")


def _neck_recipes(neck: np.ndarray | None) -> tuple[Recipe, ...]:
    """Shapes that correct linear-blend skinning of the neck, one per rotation sign used.

    ``neckPitchPos`` at weight 1 is the exact skin at the animation's largest positive pitch,
    brought back to rest space through the skinning (``Neg`` for negative angles; ``Yaw``,
    ``Roll`` alike); its weight is the angle over that peak.
    """
    if neck is None:
        return ()
    out = []
    for k, axis in enumerate(NECK_AXES):
        for sign, tag in ((1.0, "Pos"), (-1.0, "Neg")):
            peak = float(np.max(sign * neck[:, k], initial=0.0))
            if peak > 1e-6:
                v = [0.0, 0.0, 0.0]
                v[k] = sign * peak
                out.append(Recipe(f"neck{axis}{tag}", {}, 0.0, neck=tuple(v)))
    return tuple(out)


def _animation_arrays(anim: Mapping, ev) -> tuple:
    frames = np.asarray(anim["frames"], np.float64)
    nf = len(frames)
    acts = ev.rig.check_activations(ev.activation_matrix(anim.get("muscles") or {}, nf))
    jaw = np.asarray(anim.get("jaw", np.zeros(nf)), np.float64).reshape(nf)
    neck = np.asarray(anim.get("neck", np.zeros((nf, 3))), np.float64).reshape(nf, 3)
    gaze = np.asarray(anim.get("gaze", np.zeros((nf, 2))), np.float64).reshape(nf, 2)
    return frames, float(anim.get("fps", 24.0)), acts, jaw, neck, gaze


def build_rig(head, anim: Mapping | None = None, *, options: RigOptions = RigOptions(),
              cache: Mapping | None = None, evaluator=None,
              progress: Callable[[str, int], None] | None = None) -> tuple[BlendRig, dict]:
    """Bake a blend-shape rig of ``head`` and, optionally, of an animation.

    Parameters
    ----------
    head : lw_usd.face.model.Head
    anim : mapping like :func:`lw_usd.usd.read_animation`'s result (``fps``, ``frames``,
        ``muscles``, ``jaw``, ``neck``, ``gaze``), optional
    cache : mapping with ``fps``, ``frames (F,)``, ``points (F, n, 3)`` (the skin's
        topology), optional: weights are solved from these points (``--solve``); the head is
        assumed unrotated (neck at rest) and the jaw joint follows the ``jawOpen`` weight
    evaluator : a prebuilt HeadEvaluator (form "mesh"), optional
    progress : ``progress(stage, n)`` called as exact frames are evaluated (``"frames"``, n
        frames more); a take longer than ``options.fit_frames`` is evaluated more than once,
        and first says how many evaluations there will be in all (``"total"``, n); it says
        how many frames the correctives are fitted to (``"fit"``, n), and before a refit how
        many frames outside the sample it does for (``"refit"``, n)

    Returns
    -------
    rig : BlendRig
    report : dict   shape counts, inbetweens, correctives, per-frame max/RMS error (cm) with and
        without correctives, timings (s)
    """
    from lw_usd.face.evaluate import make_head_evaluator

    o = options
    if o.set_name not in SETS:
        raise UsageError(f"--set: expected one of {', '.join(SETS)}, got {o.set_name!r}")
    if not o.tolerance > 0:
        raise UsageError(f"--tolerance: expected a length > 0 cm, got {o.tolerance}")
    if o.corrective_inbetweens not in ("auto", 0):
        raise UsageError(f"--corrective-inbetweens: expected auto or 0, got "
                         f"{o.corrective_inbetweens!r}")
    if isinstance(o.fit_frames, bool) or not isinstance(o.fit_frames, int | np.integer) \
            or o.fit_frames < 1:
        raise UsageError(f"--fit-frames: expected an integer >= 1, got {o.fit_frames!r}")
    if o.correctives not in ("auto", "off"):
        raise UsageError(f"--correctives: expected auto or off, got {o.correctives!r}")
    if anim is not None and cache is not None:
        raise UsageError("--anim and --solve: expected one source of motion, got both")
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    ev = evaluator or make_head_evaluator(head, form="mesh",
                                          samples_per_patch=o.samples_per_patch)
    tess = ev.tessellation

    def tick(stage: str, n: int) -> None:
        if progress:
            progress(stage, n)

    zero = ev.evaluate(np.zeros((1, len(ev.muscle_names))), np.zeros(1), np.zeros((1, 3)),
                       np.zeros((1, 2)))
    neutral, normals = zero.points[0], zero.normals[0]
    if anim is not None:
        frames, fps, acts, jaw, neck, gaze = _animation_arrays(anim, ev)
    elif cache is not None:
        frames = np.asarray(cache["frames"], np.float64)
        fps = float(cache.get("fps", 24.0))
        nf = len(frames)
        acts, jaw = None, np.zeros(nf)
        neck, gaze = np.zeros((nf, 3)), np.zeros((nf, 2))
        cache_pts = cache["points"]         # an array, or read a block at a time
        if not hasattr(cache_pts, "shape"):
            cache_pts = np.asarray(cache_pts, np.float32)
        if cache_pts.shape[1:] != neutral.shape:
            raise UsageError(f"--solve: expected points of the skin's topology "
                             f"({neutral.shape[0]} points), got {cache_pts.shape[1:]}")
    else:
        frames, fps = np.zeros(1), 24.0
        acts, jaw, neck, gaze = (np.zeros((1, len(ev.muscle_names))), np.zeros(1),
                                 np.zeros((1, 3)), np.zeros((1, 2)))
    jaw_deg = JAW_DEGREES
    if o.set_name == "muscles" and anim is not None:
        jaw_deg = max(JAW_DEGREES, float(np.ceil(np.max(jaw, initial=0.0))))
    recipes = make_recipes(o.set_name, tuple(ev.muscle_names), style=o.names,
                           jaw_degrees=jaw_deg)
    if o.set_name != "muscles":
        jaw_deg = next((r.jaw for r in recipes if r.name.lower() == "jawopen"), jaw_deg)
    # skin binding: neck weights fitted to the exact response to head rotation
    fp = np.asarray(FIT_POSES, np.float64)
    posed = ev.evaluate(np.zeros((len(fp), len(ev.muscle_names))), np.zeros(len(fp)), fp,
                        np.zeros((len(fp), 2))).points
    neck_w = fit_neck_weights(neutral, posed, head.bones)
    n_set = len(recipes)
    recipes = recipes + _neck_recipes(neck if anim is not None else None)

    def unpose(pts, nrm, neck_deg):
        pose = joint_local_transforms(head.bones, np.zeros(len(neck_deg)), neck_deg,
                                      np.zeros((len(neck_deg), 2)))
        xf = skinning_transforms(head.bones, pose)
        rest = unpose_points(pts, neck_w, xf)
        xf[:, :, :3, 3] = 0.0
        nr = unpose_points(nrm, neck_w, xf)
        nr /= np.maximum(np.linalg.norm(nr, axis=-1, keepdims=True), 1e-12)
        return rest.astype(np.float32), nr.astype(np.float32)

    t = time.perf_counter()
    shapes = bake_shapes(ev, recipes, tolerance=0.5 * o.tolerance, inbetweens=o.inbetweens,
                         neutral=(neutral, normals), progress=lambda n: tick("shapes", n),
                         unpose=unpose)
    timings["shapes"] = time.perf_counter() - t
    nf = len(frames)
    names = [s.name for s in shapes]
    # animation weights of the set shapes
    if o.set_name == "muscles" and acts is not None:
        col = {m: j for j, m in enumerate(ev.muscle_names)}
        w = np.zeros((nf, len(shapes)))
        for j, r in enumerate(recipes[:n_set - 1]):
            w[:, j] = acts[:, col[r.name]]
        w[:, n_set - 1] = jaw / jaw_deg
        for j, r in enumerate(recipes[n_set:], start=n_set):
            k = int(np.flatnonzero(r.neck)[0])
            w[:, j] = np.clip(neck[:, k] / r.neck[k], 0.0, 1.0)
    else:
        w = None
    report: dict = {"set": o.set_name, "shapes": len(shapes),
                    "null_shapes": sum(s.null for s in shapes),
                    "inbetweens": int(sum(s.n_inbetweens for s in shapes)),
                    "max_inbetweens": int(max((s.n_inbetweens for s in shapes), default=0)),
                    "tolerance_cm": o.tolerance, "frames": nf, "points": int(len(neutral))}
    correctives: tuple[Shape, ...] = ()
    pairs = np.zeros((0, 3), np.int64)
    if anim is not None or cache is not None:
        t = time.perf_counter()
        pts = support_points(shapes)
        pose = joint_local_transforms(head.bones, jaw, neck, gaze)
        exact = _Exact(ev, neutral, pts, neck_w, skinning_transforms(head.bones, pose),
                       bool(np.any(neck != 0)), acts, jaw, neck, gaze,
                       cache_pts if cache is not None else None, tick)
        jaw_cols = [k for k, n in enumerate(names) if n.lower() == "jawopen"]
        fit_kw = None
        if o.correctives == "auto":
            fit_kw = {"names": names, "tolerance": o.tolerance, "budget": o.budget,
                      "active": np.array([not s.null for s in shapes]),
                      "modulator": jaw_cols[0] if jaw_cols and o.jaw_triples else None,
                      "overlap": shape_overlap(shapes, len(neutral),
                                               OVERLAP_EPS * o.tolerance),
                      "profile": PROFILE if o.corrective_inbetweens == "auto" else ()}
        solved = w is None
        if nf <= o.fit_frames:
            w, correctives, pairs, err0, err = _fit_whole_take(
                exact, shapes, w, o, fit_kw, timings, t)
        else:
            w, correctives, pairs, err0, err = _fit_long_take(
                exact, shapes, w, o, fit_kw, timings, t, report)
        report.setdefault("fit_frames", nf if fit_kw is not None else 0)
        report.setdefault("fit_rounds", 1 if fit_kw is not None else 0)
        if solved and cache is not None and jaw_cols:
            jaw = w[:, jaw_cols[0]] * jaw_deg        # the lower teeth follow the solved jaw
        report["without_correctives"] = _summary(*err0, len(neutral))
        report["with_correctives"] = _summary(*err, len(neutral))
        summ = report["with_correctives"]
        report["max_error_cm"] = summ["max_cm"]
        report["rms_error_cm"] = summ["rms_cm"]
        report["within_tolerance"] = bool(summ["max_cm"] <= o.tolerance)
    all_shapes = tuple(shapes) + tuple(correctives)
    if w is None:
        w = np.zeros((nf, len(shapes)))
    w_all = np.concatenate([w, corrective_weights(w, pairs)], 1) if len(pairs) else w
    report["correctives"] = len(correctives)
    report["corrective_inbetweens"] = int(sum(s.n_inbetweens for s in correctives))
    report["largest_corrective_offset_cm"] = float(max(
        (np.abs(s.offsets).max() for s in correctives), default=0.0))
    report["shapes_total"] = len(all_shapes)
    timings["total"] = time.perf_counter() - t0
    report["seconds"] = {k: round(v, 3) for k, v in timings.items()}
    st = np.asarray(tess.uv, np.float64) / np.asarray(head.surface.patch_dims, np.float64)
    rig = BlendRig(head, np.asarray(neutral, np.float32), np.asarray(normals, np.float32),
                   np.asarray(tess.face_vertex_counts, np.int32),
                   np.asarray(tess.face_vertex_indices, np.int32), st.astype(np.float32),
                   neck_w, all_shapes, frames, fps, w_all.astype(np.float32), jaw, neck, gaze,
                   float(jaw_deg),
                   {"set": o.set_name, "tolerance": float(o.tolerance),
                    "inbetweens": str(o.inbetweens), "correctives": o.correctives,
                    "corrective_inbetweens": str(o.corrective_inbetweens),
                    "names": o.names, "source": "solve" if cache is not None else
                    ("animation" if anim is not None else "none")})
    return rig, report


class _Exact:
    """The exact frames of a take, a block at a time: the skin at the support points, posed
    and in rest space, and the errors of the points no shape moves (the rig leaves them at
    the skinned neutral)."""

    def __init__(self, ev, neutral, pts, neck_w, xf, moving: bool, acts, jaw, neck, gaze,
                 cache_pts, tick) -> None:
        self.ev, self.neutral, self.pts, self.neck_w, self.xf = ev, neutral, pts, neck_w, xf
        self.other = np.setdiff1d(np.arange(len(neutral)), pts)
        self.moving, self.cache_pts, self.tick = moving, cache_pts, tick
        self.acts, self.jaw, self.neck, self.gaze = acts, jaw, neck, gaze
        self.frames = len(jaw)

    def posed(self, sel) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Frames ``sel`` (a slice or indices): the skin at the support points ``(b, p, 3)``
        float32, and the largest error and sum of squared errors ``(b,)`` of the others."""
        if self.cache_pts is not None:
            block = np.asarray(self.cache_pts[sel], np.float32).astype(np.float64)
        else:
            block = self.ev.evaluate(self.acts[sel], self.jaw[sel], self.neck[sel],
                                     self.gaze[sel]).points
            self.tick("frames", len(block))
        y = np.asarray(block[:, self.pts], np.float32)
        other = self.other
        if self.moving:
            rig_other = skin_points(np.broadcast_to(self.neutral[other],
                                                    (len(block), len(other), 3)),
                                    self.neck_w[other], self.xf[sel])
        else:
            rig_other = self.neutral[other].astype(np.float64)[None]
        d = np.asarray(block[:, other], np.float64) - rig_other
        sq = np.einsum("fpi,fpi->fp", d, d)
        return y, np.sqrt(sq.max(axis=1, initial=0.0)), sq.sum(axis=1)

    def rest(self, y_posed: np.ndarray, sel) -> np.ndarray:
        """``y_posed`` of frames ``sel`` brought back to rest space (itself if the neck is
        still)."""
        if not self.moving:
            return y_posed
        return unpose_points(y_posed, self.neck_w[self.pts], self.xf[sel])

    def blocks(self, frames: np.ndarray | None = None):
        """Slices of the take (``frames`` None) or index arrays of ``frames``, BLOCK long."""
        if frames is None:
            for s in range(0, self.frames, BLOCK):
                yield slice(s, min(s + BLOCK, self.frames))
        else:
            for s in range(0, len(frames), BLOCK):
                yield frames[s:s + BLOCK]

    def errors(self, y_posed, y_rest, resid, sel) -> tuple[np.ndarray, np.ndarray]:
        """Per-frame (largest, sum of squared) posed errors of frames ``sel`` at the support
        points, for the rest-space residual ``resid``."""
        return _posed_errors(y_posed, y_rest, resid, self.neck_w[self.pts], self.xf[sel],
                             self.moving)


def _fit_whole_take(exact: _Exact, shapes, w, o: RigOptions, fit_kw, timings, t):
    """Weights and correctives fitted to every frame of the take at once (its exact frames
    held in memory: ~0.9 MB a frame for the default head)."""
    nf, pts, neutral = exact.frames, exact.pts, exact.neutral
    y_posed = np.empty((nf, len(pts), 3), np.float32)
    other_max, other_sq = np.zeros(nf), np.zeros(nf)
    for sl in exact.blocks():
        y_posed[sl], other_max[sl], other_sq[sl] = exact.posed(sl)
    timings["exact_frames"] = time.perf_counter() - t
    t = time.perf_counter()
    if exact.moving:
        y_rest = np.empty_like(y_posed)
        for sl in exact.blocks():
            y_rest[sl] = exact.rest(y_posed[sl], sl)
    else:
        y_rest = y_posed
    if w is None:
        w = solve_weights(neutral, shapes, y_rest, smoothing=o.smoothing)
    timings["weights"] = time.perf_counter() - t
    t = time.perf_counter()
    resid = _residual(y_rest, neutral[pts], shapes, w, pts, len(neutral))
    err0 = exact.errors(y_posed, y_rest, resid, slice(None))
    correctives, pairs = (), np.zeros((0, 3), np.int64)
    if fit_kw is not None:
        exact.tick("fit", nf)
        fit = fit_correctives(resid, pts, w, other_max=other_max, **fit_kw)
        correctives, pairs = fit.shapes, fit.pairs
        resid = fit.residual.reshape(resid.shape)
    timings["correctives"] = time.perf_counter() - t
    err = exact.errors(y_posed, y_rest, resid, slice(None))
    return w, correctives, pairs, (err0, other_max, other_sq), (err, other_max, other_sq)


def fit_sample(weights: np.ndarray, frame_max: np.ndarray, n: int,
               include: np.ndarray | None = None) -> np.ndarray:
    """The frames ``(k,)``, ``k <= n``, ascending, that a long take's correctives are fitted
    to: ``include`` (frames an earlier fit missed, most important first), up to a quarter of
    ``n``; the frames with the largest ``frame_max`` (the errors the correctives are for), half
    of ``n``; the frame where each shape's weight peaks (the drivers' extremes), up to an
    eighth; frames evenly spaced over the rest of the take up to ``n``."""
    nf = len(frame_max)
    if nf <= n:
        return np.arange(nf)

    def first(order, count, chosen):
        order = np.asarray(order, np.int64)
        return np.union1d(chosen, order[~np.isin(order, chosen)][:max(count, 0)])

    chosen = np.zeros(0, np.int64)
    if include is not None:
        chosen = first(include, n // 4, chosen)
    chosen = first(np.argsort(-np.asarray(frame_max), kind="stable"), n // 2, chosen)
    w = np.asarray(weights)
    if w.size:
        peaks = np.unique(np.argmax(w, axis=0)[w.max(axis=0, initial=0.0) > 0])
        chosen = first(peaks, n // 8, chosen)
    rest = np.setdiff1d(np.arange(nf), chosen)
    k = n - len(chosen)
    if k > 0 and len(rest):
        chosen = np.union1d(chosen, rest[np.unique(np.linspace(0, len(rest) - 1, k)
                                                   .round().astype(np.int64))])
    return chosen.astype(np.int64)


def _fit_long_take(exact: _Exact, shapes, w, o: RigOptions, fit_kw, timings, t, report):
    """Weights and correctives of a take longer than ``o.fit_frames``, in bounded memory.

    The take is evaluated a block at a time: the weights solved from every frame's
    projections (sets other than muscles); the errors before correctives, which choose the
    sample; the :func:`fit_sample` frames the correctives are fitted to, held in memory; the
    errors of the finished rig, its correctives played as the rig plays them. Should frames
    outside the sample miss the tolerance by more than any frame inside it, the fit is done
    again with them in the sample (at most FIT_ROUNDS fits; the one with the smallest
    largest error is kept). Memory grows with ``o.fit_frames``, not with the take."""
    nf, pts, neutral = exact.frames, exact.pts, exact.neutral
    base, n = neutral[pts], len(neutral)
    solve = w is None
    fit = fit_kw is not None
    total = nf * (1 + solve + fit) + (o.fit_frames if fit else 0)
    exact.tick("total", total)
    if solve:
        solver = WeightSolver(neutral, shapes)
        proj = np.empty((nf, solver.width))
        for sl in exact.blocks():
            y_posed, _, _ = exact.posed(sl)
            proj[sl] = solver.project(exact.rest(y_posed, sl))
        w = solver.solve(proj, smoothing=o.smoothing)
        del proj
    timings["weights"] = time.perf_counter() - t
    t = time.perf_counter()
    m = offset_matrix(shapes, n, pts).astype(np.float32)
    other_max, other_sq = np.zeros(nf), np.zeros(nf)
    e0 = (np.zeros(nf), np.zeros(nf))
    for sl in exact.blocks():
        y_posed, other_max[sl], other_sq[sl] = exact.posed(sl)
        y_rest = exact.rest(y_posed, sl)
        resid = _residual(y_rest, base, shapes, w[sl], pts, n, m=m)
        e0[0][sl], e0[1][sl] = exact.errors(y_posed, y_rest, resid, sl)
    timings["exact_frames"] = time.perf_counter() - t
    t = time.perf_counter()
    err0 = (e0, other_max, other_sq)
    if not fit:
        return w, (), np.zeros((0, 3), np.int64), err0, err0
    tolerance = fit_kw["tolerance"]
    key = np.maximum(e0[0], other_max)
    include = np.zeros(0, np.int64)
    best = None
    for rnd in range(FIT_ROUNDS):
        sample = fit_sample(w, key, o.fit_frames, include)
        resid = np.empty((len(sample), len(pts), 3), np.float32)
        at = 0
        for idx in exact.blocks(sample):
            y_posed, _, _ = exact.posed(idx)
            resid[at:at + len(idx)] = _residual(exact.rest(y_posed, idx), base, shapes,
                                                w[idx], pts, n, m=m)
            at += len(idx)
        if rnd == 0:
            exact.tick("fit", len(sample))
        found = fit_correctives(resid, pts, w[sample], other_max=other_max[sample], **fit_kw)
        correctives, pairs = found.shapes, found.pairs
        del resid, found                    # the fit's residual is as large as the sample's
        every = tuple(shapes) + tuple(correctives)
        w_all = np.concatenate([w, corrective_weights(w, pairs)], 1) if len(pairs) else w
        m_all = offset_matrix(every, n, pts).astype(np.float32)
        e1 = (np.zeros(nf), np.zeros(nf))
        for sl in exact.blocks():
            y_posed, _, _ = exact.posed(sl)
            y_rest = exact.rest(y_posed, sl)
            resid = _residual(y_rest, base, every, w_all[sl], pts, n, m=m_all)
            e1[0][sl], e1[1][sl] = exact.errors(y_posed, y_rest, resid, sl)
        worst = np.maximum(e1[0], other_max)
        if best is None or worst.max() < best[0]:
            best = (worst.max(), correctives, pairs, e1, sample)
        # frames outside the sample that the rig misses by more than it misses any inside:
        # fitted again with them in the sample (a miss inside is the fit's own limit, which
        # another sample does not lift)
        missed = worst > max(tolerance, float(worst[sample].max(initial=0.0)))
        missed[sample] = False
        if not missed.any() or rnd == FIT_ROUNDS - 1:
            break
        new = np.flatnonzero(missed)
        include = np.concatenate([include, new[np.argsort(-worst[new], kind="stable")]])
        total += nf + o.fit_frames
        exact.tick("refit", len(new))
        exact.tick("total", total)
    report["fit_rounds"] = rnd + 1
    _, correctives, pairs, e1, sample = best    # the fit with the smallest largest error
    report["fit_frames"] = int(len(sample))
    timings["correctives"] = time.perf_counter() - t
    return w, correctives, pairs, err0, (e1, other_max, other_sq)


def _residual(y_rest: np.ndarray, base: np.ndarray, shapes, w: np.ndarray, pts: np.ndarray,
              n: int, m=None) -> np.ndarray:
    """``y_rest - deform(...)`` at the support points, ``(F, p, 3)`` float32 (sparse product;
    ``m``: ``offset_matrix(shapes, n, pts)`` as float32, when already made)."""
    if m is None:
        m = offset_matrix(shapes, n, pts).astype(np.float32)
    coef = coefficient_matrix(shapes, w).astype(np.float32)
    delta = np.asarray((m.T @ coef.T).T).reshape(len(w), -1, 3)
    out = np.asarray(y_rest, np.float32) - base.astype(np.float32)[None]
    out -= delta
    return out


def _posed_errors(y_posed, y_rest, resid, nw, xf, moving: bool) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame (max, sum of squares) of the posed error at the support points."""
    if moving:
        d = np.asarray(y_posed, np.float64) - skin_points(np.asarray(y_rest, np.float64) -
                                                          resid, nw, xf)
    else:
        d = resid
    d = np.asarray(d).reshape(len(d), -1)
    sq = np.square(d[:, 0::3])
    sq += np.square(d[:, 1::3])
    sq += np.square(d[:, 2::3])
    return np.sqrt(sq.max(axis=1, initial=0.0)), sq.sum(axis=1, dtype=np.float64)


def _summary(err, other_max, other_sq, n: int) -> dict:
    fmax = np.maximum(err[0], other_max)
    frms = np.sqrt((err[1] + other_sq) / n)
    return {"max_cm": float(fmax.max(initial=0.0)), "rms_cm": float(np.sqrt(np.mean(frms ** 2))),
            "frame_max_cm": [round(float(x), 6) for x in fmax],
            "frame_rms_cm": [round(float(x), 6) for x in frms]}
