"""Animation layers: overs with time samples only, round trips, composition over a head."""

from __future__ import annotations

import numpy as np
import pytest
from pxr import Sdf, Usd
from usd_fixtures import make_small_head, make_small_performance

from lw_usd.errors import AnimationError, FaceError, MissingPrim, OutputError
from lw_usd.usd import read_animation, read_head, write_animation, write_head


def f32(a) -> np.ndarray:
    return np.asarray(a, np.float64).astype(np.float32).astype(np.float64)


@pytest.fixture
def files(tmp_path):
    head, anim = tmp_path / "head.usda", tmp_path / "anim.usda"
    write_head(make_small_head(), head)
    write_animation(make_small_performance(), anim)
    shot = tmp_path / "shot.usda"
    shot.write_text('#usda 1.0\n(\n    subLayers = [@./anim.usda@, @./head.usda@]\n)\n')
    return head, anim, shot


def test_layer_holds_only_overs_with_samples(files):
    _, anim, _ = files
    layer = Sdf.Layer.FindOrOpen(str(anim))
    specs = []
    layer.Traverse(Sdf.Path.absoluteRootPath, specs.append)
    for path in specs:
        spec = layer.GetObjectAtPath(path)
        if isinstance(spec, Sdf.PrimSpec):
            assert spec.specifier == Sdf.SpecifierOver, path
        elif isinstance(spec, Sdf.AttributeSpec):
            assert not spec.HasDefaultValue(), path
            assert layer.GetNumTimeSamplesForPath(path) == 5, path
    assert layer.timeCodesPerSecond == 24 and layer.framesPerSecond == 24
    assert (layer.startTimeCode, layer.endTimeCode) == (0, 4)
    assert layer.defaultPrim == "Head"
    assert layer.customLayerData["langwidere:generator"] == "lw_usd.usd.write_animation"


def test_round_trip(files):
    _, anim, _ = files
    perf = make_small_performance()
    back = read_animation(anim)
    assert back["fps"] == 24.0
    np.testing.assert_array_equal(back["frames"], perf["frames"])
    for key in ("jaw", "neck", "gaze"):
        np.testing.assert_array_equal(back[key], f32(perf[key]))
    assert sorted(back["muscles"]) == sorted(perf["muscles"])
    for name, values in perf["muscles"].items():
        np.testing.assert_array_equal(back["muscles"][name], f32(values))


def test_write_read_write_is_byte_identical(tmp_path, files):
    _, anim, _ = files
    again = tmp_path / "again.usda"
    write_animation(read_animation(anim), again)
    assert again.read_bytes() == anim.read_bytes()


def test_composes_over_the_head(files):
    head, _, shot = files
    back = read_animation(shot)
    np.testing.assert_array_equal(back["jaw"], f32(make_small_performance()["jaw"]))
    assert read_head(shot).name == read_head(head).name
    stage = Usd.Stage.Open(str(shot))
    attr = stage.GetPrimAtPath("/Head/Muscles/ZygomaticMajor_L").GetAttribute(
        "lw:muscle:activation")
    assert attr.Get(Usd.TimeCode.Default()) == 0.0 and attr.Get(4) == 1.0


def test_defaults_where_unauthored(files):
    head, _, _ = files
    back = read_animation(head, frames=[0, 1, 2])
    np.testing.assert_array_equal(back["jaw"], np.zeros(3))
    np.testing.assert_array_equal(back["neck"], np.zeros((3, 3)))
    assert sorted(back["muscles"]) == ["OrbicularisOculi_L", "ZygomaticMajor_L"]
    assert all(np.all(v == 0) for v in back["muscles"].values())


def test_frames_between_samples_interpolate(files):
    _, _, shot = files
    back = read_animation(shot, frames=[0.5, 3.5])
    np.testing.assert_allclose(back["jaw"], [1.25, 8.75])


def test_performance_dataclass_and_head_under_another_prim(tmp_path):
    from lw_usd.anim.performance import make_performance_data

    frames = np.arange(3.0)
    perf = make_performance_data(30.0, frames, {"ZygomaticMajor_L": [0.0, 0.5, 1.0]},
                                 jaw=[0.0, 1.0, 2.0])
    path = tmp_path / "anim.usda"
    prim = write_animation(perf, path, head_prim="/World/Bob")
    assert prim.GetPath() == Sdf.Path("/World/Bob")
    back = read_animation(path, "/World/Bob")
    assert back["fps"] == 30.0
    np.testing.assert_array_equal(back["muscles"]["ZygomaticMajor_L"], [0.0, 0.5, 1.0])
    assert len(back["muscles"]) == len(perf.muscles)
    assert Sdf.Layer.FindOrOpen(str(path)).defaultPrim == "World"
    with pytest.raises(MissingPrim, match="</Head>"):
        read_animation(path, "/Head")


def _perf(**changes):
    p = make_small_performance()
    p.update(changes)
    return p


@pytest.mark.parametrize("changes, match, reason", [
    ({"fps": 0}, "fps: expected a finite number > 0", "zero frame rate"),
    ({"fps": "fast"}, "fps: expected a number", "not a number"),
    ({"frames": np.array([0.0, 2.0, 1.0, 3.0, 4.0])}, "strictly increasing", "unordered"),
    ({"frames": np.zeros((5, 1))}, r"frames: expected shape \(F,\)", "2-D frames"),
    ({"frames": []}, "at least one frame", "empty"),
    ({"jaw": np.zeros(4)}, r"jaw: expected shape \(5,\)", "short jaw"),
    ({"neck": np.zeros((5, 2))}, r"neck: expected shape \(5, 3\)", "neck needs 3 angles"),
    ({"gaze": np.full((5, 2), np.nan)}, "gaze: expected finite", "NaN gaze"),
    ({"muscles": {"Frontalis_L": np.full(5, 1.5)}}, r"expected values in \[0, 1\]",
     "activation above 1"),
    ({"muscles": {"A B": np.zeros(5), "A_B": np.zeros(5)}}, "distinct prim names",
     "names collide"),
    ({"muscles": [1, 2]}, "expected a mapping", "muscles not a mapping"),
])
def test_bad_performances(tmp_path, changes, match, reason):
    err = FaceError if "distinct" in match else AnimationError
    with pytest.raises(err, match=match):
        write_animation(_perf(**changes), tmp_path / "anim.usda")
    assert list(tmp_path.iterdir()) == [], reason


def test_bad_targets(tmp_path):
    with pytest.raises(OutputError, match="does not exist"):
        write_animation(make_small_performance(), tmp_path / "no" / "anim.usda")
    with pytest.raises(Exception, match="absolute prim path"):
        write_animation(make_small_performance(), tmp_path / "a.usda", head_prim="Head")
