"""``lw anim --say TEXT --audio auto|none|FILE.wav [--voice V]``: the line's sound."""

from __future__ import annotations

import os
import shutil
import sys
import wave
from pathlib import Path

import numpy as np
import pytest
from pxr import Usd, UsdMedia

from lw_usd.anim.audio import speech_span
from lw_usd.usd import read_animation, validate_stage
from pipeline.cli import main

SAY = "Hello there, how are you?"


def write_wav(path: Path, rate: int = 16000) -> Path:
    t = np.arange(int(1.6 * rate)) / rate
    x = np.where((t > 0.2) & (t < 1.3), 0.4 * np.sin(2 * np.pi * 220 * t), 0.0)
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(np.round(x * 32767).astype("<i2").tobytes())
    return path


@pytest.fixture
def fake_espeak(tmp_path, monkeypatch):
    """An ``espeak-ng`` first on PATH that logs each call to ``calls.txt`` and writes a WAV
    (or fails with ``Error: boom`` after writing half a file when the text says 'fail')."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    exe = bin_dir / "espeak-ng"
    log = tmp_path / "calls.txt"
    exe.write_text(f"""#!{sys.executable}
import math, struct, sys, wave
args = sys.argv[1:]
out = args[args.index("-w") + 1]
text = sys.stdin.read()
open({str(log)!r}, "a").write(" ".join(args[:-1]) + " | " + text + "\\n")
if "fail" in text:
    open(out, "wb").write(b"RIFF\\0\\0")
    sys.stderr.write("Error: boom\\n")
    sys.exit(1)
w = wave.open(out, "wb")
w.setnchannels(1); w.setsampwidth(2); w.setframerate(8000)
w.writeframes(b"".join(struct.pack("<h", int(8000 * math.sin(i / 5)) if 800 < i < 9000 else 0)
                       for i in range(10000)))
w.close()
""")
    exe.chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}")
    return log


_STAGES: list = []  # prims do not keep their stage alive


def audio_prim(path: Path):
    stage = Usd.Stage.Open(str(path))
    _STAGES.append(stage)
    prim = stage.GetPrimAtPath("/Head/Audio")
    return UsdMedia.SpatialAudio(prim) if prim else None


def test_audio_none_never_runs_espeak(tmp_path, fake_espeak, capsys):
    out = tmp_path / "a.usda"
    assert main(["anim", "--duration", "2", "--say", SAY, "--audio", "none", "-o",
                 str(out)]) == 0
    assert not fake_espeak.exists()
    assert not (tmp_path / "a.wav").exists() and audio_prim(out) is None
    assert capsys.readouterr().err == ""


def test_audio_auto_synthesizes_beside_the_layer(tmp_path, fake_espeak, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "out").mkdir()
    assert main(["anim", "--duration", "2", "--say", SAY, "--voice", "en-gb", "-o",
                 "out/a.usda"]) == 0
    assert fake_espeak.read_text() == f"-b 1 -v en-gb -s 210 -w | {SAY}\n"
    wav = tmp_path / "out" / "a.wav"
    sound = audio_prim(tmp_path / "out" / "a.usda")
    assert sound.GetFilePathAttr().Get().path == "./a.wav"
    onset, _ = speech_span(wav)
    back = read_animation(tmp_path / "out" / "a.usda")["audio"]
    assert back["path"] == str(wav) and back["offset"] == pytest.approx(0.3 - onset)
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["a.usda", "a.wav"]


def test_audio_file_sets_the_timing(tmp_path, fake_espeak, capsys):
    wav = write_wav(tmp_path / "take.wav")
    (tmp_path / "shots").mkdir()
    out = tmp_path / "shots" / "a.usda"
    assert main(["anim", "--duration", "2", "--say", SAY, "--audio", str(wav), "-o", str(out),
                 "--json"]) == 0
    assert not fake_espeak.exists() and not (tmp_path / "shots" / "a.wav").exists()
    assert '"path": "../take.wav"' in capsys.readouterr().out
    sound = audio_prim(out)
    assert sound.GetFilePathAttr().Get().path == "../take.wav"
    onset, _ = speech_span(wav)
    assert sound.GetStartTimeAttr().Get().GetValue() == pytest.approx((0.3 - onset) * 24)
    none = tmp_path / "none.usda"
    assert main(["anim", "--duration", "2", "--say", SAY, "--audio", "none", "-o",
                 str(none)]) == 0
    assert not np.array_equal(read_animation(out)["jaw"], read_animation(none)["jaw"])
    assert validate_stage(out, strict=True) == []


def test_auto_without_espeak_says_so_once(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("PATH", str(tmp_path))
    out = tmp_path / "a.usda"
    assert main(["anim", "--duration", "2", "--say", SAY, "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "espeak-ng not found" in err and "duration model" in err
    assert not (tmp_path / "a.wav").exists() and audio_prim(out) is None


def test_failing_espeak_leaves_nothing_behind(tmp_path, fake_espeak, capsys):
    out = tmp_path / "a.usda"
    assert main(["anim", "--duration", "2", "--say", "please fail", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "espeak-ng -b 1 -v en-us" in err and "Error: boom" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bin", "calls.txt"]


def test_script_audio_auto_writes_beside_the_output(tmp_path, fake_espeak):
    script = tmp_path / "shot.toml"
    script.write_text(f'duration = 2.0\n[speech]\ntext = "{SAY}"\naudio = "auto"\n')
    (tmp_path / "out").mkdir()
    out = tmp_path / "out" / "take.usda"
    assert main(["anim", str(script), "-o", str(out)]) == 0
    assert (tmp_path / "out" / "take.wav").is_file() and not (tmp_path / "shot.wav").exists()
    assert audio_prim(out).GetFilePathAttr().Get().path == "./take.wav"


@pytest.mark.parametrize("argv, needle", [
    (["--duration", "2", "--audio", "IN"], "expected --say TEXT"),
    (["--duration", "2", "--say", "hi", "--audio", "missing.wav"], "@missing.wav@"),
    (["--duration", "2", "--say", "hi", "--audio", "IN", "-o", "IN"], "refusing to overwrite"),
    (["SCRIPT", "--audio", "none"], "not both"),
])
def test_audio_usage_errors(tmp_path, monkeypatch, capsys, argv, needle):
    monkeypatch.chdir(tmp_path)
    wav = write_wav(tmp_path / "in.wav")
    before = wav.read_bytes()
    (tmp_path / "s.toml").write_text("duration = 1.0\n")
    argv = [{"IN": "in.wav", "SCRIPT": "s.toml"}.get(a, a) for a in argv]
    if "-o" not in argv:
        argv += ["-o", "x.usda"]
    assert main(["anim", *argv]) == 2
    err = capsys.readouterr().err
    assert needle in err and err.count("\n") == 1
    assert wav.read_bytes() == before and not list(tmp_path.glob("x.*"))


@pytest.mark.skipif(shutil.which("espeak-ng") is None, reason="espeak-ng is not installed")
def test_real_espeak_round_trip(tmp_path):
    a, b = tmp_path / "a.usda", tmp_path / "b.usda"
    for out in (a, b):
        assert main(["anim", "--duration", "2.5", "--say", SAY, "-o", str(out)]) == 0
    assert (tmp_path / "a.wav").read_bytes() == (tmp_path / "b.wav").read_bytes()
    assert validate_stage(a, strict=True) == []
    back = read_animation(a)
    onset, offset = speech_span(tmp_path / "a.wav")
    assert back["audio"]["offset"] == pytest.approx(0.3 - onset)
    t = back["frames"] / back["fps"]
    open_ = t[back["jaw"] > 0.5 * back["jaw"].max()]   # the mouth moves while it is heard
    heard = (back["audio"]["offset"] + onset, back["audio"]["offset"] + offset)
    assert heard[0] - 0.2 < open_[0] < heard[0] + 0.1
    assert heard[1] - 0.3 < open_[-1] < heard[1]
