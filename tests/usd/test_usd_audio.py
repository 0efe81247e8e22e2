"""The speech line's sound in animation layers: a UsdMedia SpatialAudio prim under the head."""

from __future__ import annotations

import wave

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdMedia
from usd_fixtures import make_small_head, make_small_performance

from lw_usd.anim.performance import AudioRef
from lw_usd.errors import AnimationError
from lw_usd.usd import read_animation, validate_stage, write_animation, write_head

FPS = 24.0


def write_wav(path, seconds: float = 1.5, rate: int = 8000):
    t = np.arange(int(seconds * rate)) / rate
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes((3000 * np.sin(2 * np.pi * 200 * t)).astype("<i2").tobytes())
    return path


def perf_with(audio, frames: int = 72) -> dict:
    return {**make_small_performance(frames), "audio": audio}


@pytest.fixture
def wav(tmp_path):
    (tmp_path / "sounds").mkdir()
    return write_wav(tmp_path / "sounds" / "line.wav")


def audio_prim(path):
    stage = Usd.Stage.Open(str(path))
    return stage, stage.GetPrimAtPath("/Head/Audio")


def test_spatial_audio_prim_and_attributes(tmp_path, wav):
    out = tmp_path / "anim.usda"
    write_animation(perf_with(AudioRef(str(wav), 0.25)), out)
    layer = Sdf.Layer.FindOrOpen(str(out))
    spec = layer.GetPrimAtPath("/Head/Audio")
    assert spec.specifier == Sdf.SpecifierDef and spec.typeName == "SpatialAudio"
    assert layer.GetPrimAtPath("/Head").specifier == Sdf.SpecifierOver
    stage, prim = audio_prim(out)
    sound = UsdMedia.SpatialAudio(prim)
    assert prim.IsA(UsdMedia.SpatialAudio)
    assert sound.GetFilePathAttr().Get().path == "./sounds/line.wav"
    assert sound.GetFilePathAttr().Get().resolvedPath == str(wav)
    assert sound.GetAuralModeAttr().Get() == "nonSpatial"
    assert sound.GetPlaybackModeAttr().Get() == "onceFromStartToEnd"
    assert sound.GetStartTimeAttr().Get().GetValue() == pytest.approx(0.25 * FPS)
    assert sound.GetEndTimeAttr().Get().GetValue() == pytest.approx((0.25 + 1.5) * FPS)
    assert not sound.GetMediaOffsetAttr().HasAuthoredValue()
    for name in ("filePath", "auralMode", "playbackMode", "startTime", "endTime"):
        assert prim.GetAttribute(name).GetVariability() == Sdf.VariabilityUniform
    assert validate_stage(out, strict=True) == []


def test_read_animation_returns_the_audio(tmp_path, wav):
    out = tmp_path / "anim.usda"
    write_animation(perf_with(AudioRef(str(wav), 0.25)), out)
    back = read_animation(out)
    assert back["audio"] == {"path": str(wav), "asset": "./sounds/line.wav",
                             "offset": pytest.approx(0.25), "prim": "/Head/Audio"}
    again = tmp_path / "again.usda"
    write_animation(back, again)
    assert again.read_bytes() == out.read_bytes()


def test_end_is_clipped_to_the_last_frame_and_relative_paths_kept(tmp_path, wav):
    out = tmp_path / "anim.usda"
    write_animation(perf_with({"path": "sounds/line.wav", "offset": 1.0}, frames=30), out)
    _, prim = audio_prim(out)
    sound = UsdMedia.SpatialAudio(prim)
    assert sound.GetFilePathAttr().Get().path == "./sounds/line.wav"
    assert sound.GetEndTimeAttr().Get().GetValue() == 29.0  # the file would run to 60


def test_sound_starting_before_the_first_frame_skips_in(tmp_path, wav):
    out = tmp_path / "sub" / "anim.usda"
    out.parent.mkdir()
    write_animation(perf_with(AudioRef(str(wav), -0.1)), out)
    _, prim = audio_prim(out)
    sound = UsdMedia.SpatialAudio(prim)
    assert sound.GetFilePathAttr().Get().path == "../sounds/line.wav"
    assert sound.GetStartTimeAttr().Get().GetValue() == 0.0
    assert sound.GetMediaOffsetAttr().Get() == pytest.approx(0.1)
    assert read_animation(out)["audio"]["offset"] == pytest.approx(-0.1)
    assert validate_stage(out, strict=True) == []


def test_missing_file_still_writes_and_reads(tmp_path):
    out = tmp_path / "anim.usda"
    write_animation(perf_with(AudioRef("later.wav", 0.5), frames=30), out)
    _, prim = audio_prim(out)
    assert UsdMedia.SpatialAudio(prim).GetEndTimeAttr().Get().GetValue() == 29.0
    assert read_animation(out)["audio"]["path"] == str(tmp_path / "later.wav")


def test_composes_over_a_head_in_a_shot(tmp_path, wav):
    write_head(make_small_head(), tmp_path / "head.usda")
    write_animation(perf_with(AudioRef(str(wav), 0.25)), tmp_path / "anim.usda")
    shot = tmp_path / "shots" / "shot.usda"
    shot.parent.mkdir()
    shot.write_text('#usda 1.0\n(\n    subLayers = [@../anim.usda@, @../head.usda@]\n)\n')
    stage = Usd.Stage.Open(str(shot))
    sounds = [p for p in stage.Traverse() if p.IsA(UsdMedia.SpatialAudio)]
    assert [str(p.GetPath()) for p in sounds] == ["/Head/Audio"]
    # the asset path is anchored to the animation layer, not to the shot
    assert UsdMedia.SpatialAudio(sounds[0]).GetFilePathAttr().Get().resolvedPath == str(wav)
    assert read_animation(shot)["audio"]["path"] == str(wav)
    assert [f for f in validate_stage(shot) if "Audio" in f.path] == []


def test_no_audio_means_no_prim(tmp_path):
    out = tmp_path / "anim.usda"
    write_animation(make_small_performance(), out)
    assert "SpatialAudio" not in out.read_text()
    assert read_animation(out)["audio"] is None


@pytest.mark.parametrize("audio, needle", [
    ({"path": "", "offset": 0}, "audio path"), ({"path": 3}, "audio path"),
    ({"path": "a.wav", "offset": "soon"}, "audio offset"),
    ({"path": "a.wav", "offset": float("nan")}, "audio offset"),
])
def test_bad_audio_is_refused(tmp_path, audio, needle):
    with pytest.raises(AnimationError, match=needle):
        write_animation(perf_with(audio), tmp_path / "anim.usda")
    assert not (tmp_path / "anim.usda").exists()
