"""read_animation's layer fast path: bitwise equal to the composed stage, taken only when safe.

The fast path reads an attribute's time samples straight from the one layer that holds them;
the composed path asks the stage (``UsdAttributeQuery.Get``) at every frame. Each test reads
the same stage both ways (the composed path by disabling the fast one) and against a naive
per-frame ``Usd.Attribute.Get`` reference, and compares the bytes.
"""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd
from usd_fixtures import make_small_head, make_small_performance

from lw_usd.errors import NonFiniteValue
from lw_usd.usd import anim_io, read_animation, write_animation, write_head

ZYG = "/Head/Muscles/ZygomaticMajor_L"
ORB = "/Head/Muscles/OrbicularisOculi_L"
ACT = "lw:muscle:activation"
#: exact sample times, between samples, before the first and after the last, repeated, unsorted
FRAMES = [0.0, 1.0, 0.5, 2.0, 3.25, 4.0, -2.0, 7.0, 2.0, 1.0, 6.5, -0.0, 3.0]


def _composed(monkeypatch, *args, **kwargs) -> dict:
    with monkeypatch.context() as m:
        m.setattr(anim_io, "_layer_samples", lambda *a: None)
        return read_animation(*args, **kwargs)


def _naive(stage: Usd.Stage, frames) -> dict:
    """Reference: one ``Usd.Attribute.Get`` per attribute and frame."""
    head = stage.GetPrimAtPath("/Head")
    out = {}
    for key, (name, shape) in anim_io.POSE_ATTRIBUTES.items():
        attr = head.GetAttribute(name)
        out[key] = np.array([attr.Get(Usd.TimeCode(t)) for t in frames],
                            np.float64).reshape(len(frames), *shape)
    for path in (ZYG, ORB):
        attr = stage.GetPrimAtPath(path).GetAttribute(ACT)
        out[path] = np.array([attr.Get(Usd.TimeCode(t)) for t in frames], np.float64)
    return out


def _assert_same(a: dict, b: dict) -> None:
    for key in ("frames", "jaw", "neck", "gaze"):
        assert a[key].dtype == b[key].dtype and a[key].shape == b[key].shape, key
        assert a[key].tobytes() == b[key].tobytes(), (key, a[key], b[key])
    assert sorted(a["muscles"]) == sorted(b["muscles"])
    for name in a["muscles"]:
        assert a["muscles"][name].tobytes() == b["muscles"][name].tobytes(), name
    assert a["fps"] == b["fps"] and a["audio"] == b["audio"]


def _assert_matches_naive(got: dict, stage: Usd.Stage, frames) -> None:
    ref = _naive(stage, frames)
    for key in ("jaw", "neck", "gaze"):
        assert got[key].tobytes() == ref[key].tobytes(), key
    assert got["muscles"]["ZygomaticMajor_L"].tobytes() == ref[ZYG].tobytes()
    assert got["muscles"]["OrbicularisOculi_L"].tobytes() == ref[ORB].tobytes()


def _count_fast(monkeypatch) -> list:
    """Record, per attribute read, whether the fast path answered."""
    taken: list = []
    real = anim_io._layer_samples

    def spy(attr, times, shape):
        out = real(attr, times, shape)
        taken.append((str(attr.GetPath()), out is not None))
        return out

    monkeypatch.setattr(anim_io, "_layer_samples", spy)
    return taken


def _over_layer(path, build) -> None:
    layer = Sdf.Layer.CreateNew(str(path))
    build(layer)
    layer.Save()


def _samples(layer: Sdf.Layer, prim: str, name: str, type_name, samples: dict) -> None:
    spec = Sdf.CreatePrimInLayer(layer, prim)
    attr = spec.attributes.get(name) or Sdf.AttributeSpec(spec, name, type_name)
    for t, v in samples.items():
        layer.SetTimeSample(attr.path, t, v)


@pytest.fixture
def layered(tmp_path):
    """head <- anim (frames 0..4) <- mid <- top, each stronger layer overriding the weaker."""
    write_head(make_small_head(), tmp_path / "head.usda")
    write_animation(make_small_performance(), tmp_path / "anim.usda")
    f, f2 = Sdf.ValueTypeNames.Float, Sdf.ValueTypeNames.Float2

    def mid(layer):
        # jaw: other samples, on other (fractional) times: these win over anim's entirely
        _samples(layer, "/Head", "lw:jaw:open", f, {0.5: 3.0, 2.0: 7.5, 3.75: 1.0 / 3.0})
        # gaze: samples in mid, then a stronger default in top holds it
        _samples(layer, "/Head", "lw:gaze", f2, {0.0: Gf.Vec2f(1, 2), 4.0: Gf.Vec2f(3, 4)})
        # Orbicularis: a single sample, held at every time
        _samples(layer, ORB, ACT, f, {2.0: 0.1})

    def top(layer):
        spec = Sdf.CreatePrimInLayer(layer, "/Head")
        gaze = Sdf.AttributeSpec(spec, "lw:gaze", f2)
        gaze.default = Gf.Vec2f(0.25, -0.5)
        # Zygomatic: an over without a value opinion (metadata only): mid/anim still decide
        zyg = Sdf.AttributeSpec(Sdf.CreatePrimInLayer(layer, ZYG), ACT, f)
        zyg.documentation = "no value here"

    _over_layer(tmp_path / "mid.usda", mid)
    _over_layer(tmp_path / "top.usda", top)
    shot = tmp_path / "shot.usda"
    shot.write_text("#usda 1.0\n(\n    subLayers = [@./top.usda@, @./mid.usda@, "
                    "@./anim.usda@, @./head.usda@]\n)\n")
    return tmp_path, shot


@pytest.mark.parametrize("held", [False, True], ids=["linear", "held"])
def test_layered_overrides_equal_composed(layered, monkeypatch, held):
    _, shot = layered
    stage = Usd.Stage.Open(str(shot))
    if held:
        stage.SetInterpolationType(Usd.InterpolationTypeHeld)
    composed = _composed(monkeypatch, stage, frames=FRAMES)
    taken = _count_fast(monkeypatch)
    fast = read_animation(stage, frames=FRAMES)
    _assert_same(fast, composed)
    _assert_matches_naive(fast, stage, FRAMES)
    # the stronger layers did override: mid's jaw, top's held gaze, mid's single sample
    jaw = dict(zip(FRAMES, fast["jaw"].tolist()))
    assert jaw[0.5] == 3.0 and jaw[2.0] == 7.5 and jaw[-2.0] == 3.0 and jaw[7.0] == np.float32(
        1.0 / 3.0)
    assert jaw[1.0] == (3.0 if held else 3.0 + (7.5 - 3.0) / 3.0)
    np.testing.assert_array_equal(fast["gaze"], np.tile([0.25, -0.5], (len(FRAMES), 1)))
    np.testing.assert_array_equal(fast["muscles"]["OrbicularisOculi_L"],
                                  np.full(len(FRAMES), np.float32(0.1)))
    # the fast path answered wherever one layer's samples decide (all but the gaze default)
    assert dict(taken) == {"/Head.lw:jaw:open": True, "/Head.lw:neck:rotate": True,
                           "/Head.lw:gaze": False, f"{ZYG}.{ACT}": True,
                           f"{ORB}.{ACT}": True}


def test_plain_animation_takes_the_fast_path(layered, monkeypatch):
    folder, _ = layered
    anim = folder / "anim.usda"
    composed = _composed(monkeypatch, anim)
    taken = _count_fast(monkeypatch)
    fast = read_animation(anim)
    _assert_same(fast, composed)
    assert len(taken) == 5 and all(ok for _, ok in taken)
    np.testing.assert_array_equal(fast["frames"], np.arange(5.0))


def test_blocks_and_offsets_fall_back(layered, monkeypatch):
    folder, _ = layered
    f, f3 = Sdf.ValueTypeNames.Float, Sdf.ValueTypeNames.Float3

    def blocks(layer):
        # neck: a value block at one time inside the samples
        _samples(layer, "/Head", "lw:neck:rotate", f3,
                 {0.0: Gf.Vec3f(1, 2, 3), 2.0: Sdf.ValueBlock(), 4.0: Gf.Vec3f(4, 5, 6)})

    def shifted(layer):
        _samples(layer, "/Head", "lw:jaw:open", f, {0.0: 1.0, 1.0: 2.0, 2.0: 4.0})

    for name, build in [("blocks", blocks), ("shifted", shifted)]:
        _over_layer(folder / f"{name}.usda", build)
    shot = folder / "fallback.usda"
    shot.write_text("#usda 1.0\n(\n    subLayers = [@./blocks.usda@, "
                    "@./shifted.usda@ (offset = 1.5; scale = 2), @./anim.usda@, "
                    "@./head.usda@]\n)\n")
    stage = Usd.Stage.Open(str(shot))
    jaw = stage.GetPrimAtPath("/Head").GetAttribute("lw:jaw:open")
    assert jaw.Get(3.5) == 2.0 and jaw.Get(2.5) == 1.5   # the offset maps the samples
    frames = [f for f in FRAMES if not 2 <= f < 4]  # the neck has no value in [2, 4)
    composed = _composed(monkeypatch, stage, frames=frames)
    taken = _count_fast(monkeypatch)
    fast = read_animation(stage, frames=frames)
    _assert_same(fast, composed)
    _assert_matches_naive(fast, stage, frames)
    assert dict(taken) == {"/Head.lw:jaw:open": False, "/Head.lw:neck:rotate": False,
                           "/Head.lw:gaze": True, f"{ZYG}.{ACT}": True, f"{ORB}.{ACT}": True}


@pytest.mark.parametrize("on", [ZYG, "/Head/Muscles"])
def test_value_clips_turn_the_fast_path_off(layered, monkeypatch, on):
    folder, _ = layered
    f = Sdf.ValueTypeNames.Float

    def clip(layer):
        _samples(layer, ZYG, ACT, f,
                 {0.0: 0.9, 1.0: 0.8, 2.0: 0.7, 3.0: 0.6})

    def clipped(layer):
        stage = Usd.Stage.Open(layer)
        prim = stage.OverridePrim(on)
        clips = Usd.ClipsAPI(prim)
        clips.SetClipAssetPaths([Sdf.AssetPath("./clip.usda")])
        clips.SetClipPrimPath(on)
        clips.SetClipActive([(2.0, 0.0)])
        clips.SetClipTimes([(2.0, 0.0), (5.0, 3.0)])

    _over_layer(folder / "clip.usda", clip)
    _over_layer(folder / "clipped.usda", clipped)
    shot = folder / "clipshot.usda"
    shot.write_text("#usda 1.0\n(\n    subLayers = [@./clipped.usda@, @./anim.usda@, "
                    "@./head.usda@]\n)\n")
    stage = Usd.Stage.Open(str(shot))
    zyg = stage.GetPrimAtPath(ZYG).GetAttribute(ACT)
    assert zyg.Get(3.0) == np.float32(0.8) and zyg.Get(1.0) == np.float32(0.9)  # clip is live
    composed = _composed(monkeypatch, stage, frames=FRAMES)
    taken = _count_fast(monkeypatch)
    fast = read_animation(stage, frames=FRAMES)
    _assert_same(fast, composed)
    _assert_matches_naive(fast, stage, FRAMES)
    assert taken == []


def test_few_frames_of_many_samples_ask_the_stage(layered, monkeypatch):
    folder, _ = layered
    taken = _count_fast(monkeypatch)
    one = read_animation(folder / "anim.usda", frames=[3.0])
    assert len(taken) == 5 and not any(ok for _, ok in taken)   # 1 frame of 5 samples
    _assert_same(one, _composed(monkeypatch, folder / "anim.usda", frames=[3.0]))


def test_non_finite_sample_raises_the_same(layered, monkeypatch):
    folder, _ = layered

    def nan(layer):
        _samples(layer, ORB, ACT, Sdf.ValueTypeNames.Float, {0.0: 0.5, 3.0: float("nan")})

    _over_layer(folder / "nan.usda", nan)
    shot = folder / "nanshot.usda"
    shot.write_text("#usda 1.0\n(\n    subLayers = [@./nan.usda@, @./anim.usda@, "
                    "@./head.usda@]\n)\n")
    with pytest.raises(NonFiniteValue) as composed:  # 1 lies between 0.5 and NaN
        _composed(monkeypatch, shot)
    with pytest.raises(NonFiniteValue, match="nan at time 1") as fast:
        read_animation(shot)
    assert str(fast.value) == str(composed.value)


def test_a_value_block_inside_the_frames_is_a_clear_error(layered):
    """A block inside the samples leaves the attribute without a value for part of the range:
    one clear error naming the attribute and the time, not a numpy exception."""
    from lw_usd.errors import MissingAttribute

    folder, _ = layered

    def blocks(layer):
        _samples(layer, "/Head", "lw:neck:rotate", Sdf.ValueTypeNames.Float3,
                 {0.0: Gf.Vec3f(1, 2, 3), 2.0: Sdf.ValueBlock(), 4.0: Gf.Vec3f(4, 5, 6)})

    _over_layer(folder / "blocks.usda", blocks)
    shot = folder / "blocked.usda"
    shot.write_text("#usda 1.0\n(\n    subLayers = [@./blocks.usda@, @./anim.usda@, "
                    "@./head.usda@]\n)\n")
    with pytest.raises(MissingAttribute, match=r"lw:neck:rotate.*no value at time 2 "):
        read_animation(shot)
