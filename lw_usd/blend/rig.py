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
from lw_usd.blend.solve import solve_weights, support_points
from lw_usd.errors import UsageError

__all__ = ["BlendRig", "RigOptions", "build_rig", "rig_points", "DEFAULT_TOLERANCE"]

#: default reconstruction tolerance, cm
DEFAULT_TOLERANCE = 0.05
BLOCK = 24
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
    progress : ``progress(stage, n)`` called as exact frames are evaluated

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
        cache_pts = np.asarray(cache["points"], np.float32)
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
        other = np.setdiff1d(np.arange(len(neutral)), pts)
        moving = bool(np.any(neck != 0))
        pose = joint_local_transforms(head.bones, jaw, neck, gaze)
        xf = skinning_transforms(head.bones, pose)
        y_posed = np.empty((nf, len(pts), 3), np.float32)
        other_max = np.zeros(nf)
        other_sq = np.zeros(nf)
        for s in range(0, nf, BLOCK):
            sl = slice(s, min(s + BLOCK, nf))
            if cache is not None:
                block = cache_pts[sl].astype(np.float64)
            else:
                block = ev.evaluate(acts[sl], jaw[sl], neck[sl], gaze[sl]).points
                tick("frames", sl.stop - sl.start)
            y_posed[sl] = block[:, pts]
            if moving:
                rig_other = skin_points(np.broadcast_to(neutral[other], (sl.stop - sl.start,
                                                                         len(other), 3)),
                                        neck_w[other], xf[sl])
            else:
                rig_other = neutral[other].astype(np.float64)[None]
            d = np.asarray(block[:, other], np.float64) - rig_other
            sq = np.einsum("fpi,fpi->fp", d, d)
            other_max[sl] = np.sqrt(sq.max(axis=1, initial=0.0))
            other_sq[sl] = sq.sum(axis=1)
        timings["exact_frames"] = time.perf_counter() - t
        t = time.perf_counter()
        if moving:
            y_rest = np.empty_like(y_posed)
            for s in range(0, nf, BLOCK):
                sl = slice(s, min(s + BLOCK, nf))
                y_rest[sl] = unpose_points(y_posed[sl], neck_w[pts], xf[sl])
        else:
            y_rest = y_posed
        jaw_cols = [k for k, n in enumerate(names) if n.lower() == "jawopen"]
        if w is None:
            w = solve_weights(neutral, shapes, y_rest, smoothing=o.smoothing)
            if cache is not None and jaw_cols:   # the lower teeth follow the solved jaw
                jaw = w[:, jaw_cols[0]] * jaw_deg
        timings["weights"] = time.perf_counter() - t
        t = time.perf_counter()
        resid = _residual(y_rest, neutral[pts], shapes, w, pts, len(neutral))
        err0 = _posed_errors(y_posed, y_rest, resid, neck_w[pts], xf, moving)
        report["without_correctives"] = _summary(err0, other_max, other_sq, len(neutral))
        if o.correctives == "auto":
            fit = fit_correctives(resid, pts, w, names, tolerance=o.tolerance,
                                  budget=o.budget, other_max=other_max,
                                  active=np.array([not s.null for s in shapes]),
                                  modulator=jaw_cols[0] if jaw_cols and o.jaw_triples
                                  else None,
                                  overlap=shape_overlap(shapes, len(neutral),
                                                        OVERLAP_EPS * o.tolerance),
                                  profile=PROFILE if o.corrective_inbetweens == "auto"
                                  else ())
            correctives, pairs = fit.shapes, fit.pairs
            resid = fit.residual.reshape(resid.shape)
        timings["correctives"] = time.perf_counter() - t
        err = _posed_errors(y_posed, y_rest, resid, neck_w[pts], xf, moving)
        report["with_correctives"] = _summary(err, other_max, other_sq, len(neutral))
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


def _residual(y_rest: np.ndarray, base: np.ndarray, shapes, w: np.ndarray, pts: np.ndarray,
              n: int) -> np.ndarray:
    """``y_rest - deform(...)`` at the support points, ``(F, p, 3)`` float32 (sparse product)."""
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
