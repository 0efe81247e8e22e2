"""``lw anim --arkit CAPTURE.csv -o ANIM.usda [--fps N]``: retarget a face-capture take."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lw_usd.anim import ARKIT_NAMES
from lw_usd.usd import read_animation
from pipeline.cli import main

SAMPLES = Path("/work/shared/data/samples/arkit_csv")
N_ROWS = 30  # one second at 30 fps


def _weights(n: int = N_ROWS) -> np.ndarray:
    """(n, 52) a take: the jaw opens, then the left corner smiles and the eyes look left."""
    t = np.linspace(0.0, 1.0, n)
    w = np.zeros((n, len(ARKIT_NAMES)))
    col = {name: j for j, name in enumerate(ARKIT_NAMES)}
    w[:, col["jawOpen"]] = np.clip(2.0 * t, 0.0, 1.0) * (t < 0.5)
    w[:, col["mouthSmileLeft"]] = np.clip(3.0 * (t - 0.5), 0.0, 1.0)
    w[:, col["eyeLookOutLeft"]] = 0.5 * (t > 0.5)
    w[:, col["eyeLookInRight"]] = 0.5 * (t > 0.5)
    return w


def write_take(path: Path, *, head: bool = True, lost_row: bool = False) -> Path:
    """A Live Link Face style CSV (PascalCase names, timecode HH:MM:SS:FF.mmm, 30 fps)."""
    names = [n[0].upper() + n[1:] for n in ARKIT_NAMES]
    extras = ["HeadYaw", "HeadPitch", "HeadRoll"] if head else []
    lines = [",".join(["Timecode", "BlendShapeCount", *names, *extras])]
    w = _weights()
    for i, row in enumerate(w):
        tc = f"01:02:03:{i % 30:02d}.000" if i < 30 else f"01:02:04:{i % 30:02d}.000"
        yaw = [f"{0.2 * i / N_ROWS:.6f}", "0.050000", "0.000000"] if head else []
        lines.append(",".join([tc, "61", *(f"{x:.6f}" for x in row), *yaw]))
        if lost_row and i == 3:
            lines.append("01:02:03:03.500,0")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_arkit_take_to_layer(tmp_path, capsys):
    take, out = write_take(tmp_path / "take.csv"), tmp_path / "a.usda"
    assert main(["anim", "--arkit", str(take), "-o", str(out), "--json"]) == 0
    assert '"frames": 30' in capsys.readouterr().out
    back = read_animation(out)
    assert back["fps"] == 30.0
    np.testing.assert_array_equal(back["frames"], np.arange(30.0))
    w = _weights()
    jaw_col = list(ARKIT_NAMES).index("jawOpen")
    np.testing.assert_allclose(back["jaw"], 30.0 * w[:, jaw_col], atol=1e-4)
    zyg = back["muscles"]["ZygomaticMajor_L"]
    assert zyg[-1] > 0.5 and np.all(zyg[:10] < 0.05)
    assert back["muscles"]["ZygomaticMajor_L"][-1] > back["muscles"]["ZygomaticMajor_R"][-1]
    assert np.all(back["gaze"][-5:, 0] > 5.0)          # eyes to the character's left
    # neck from the head columns (radians -> degrees; pitch, yaw, roll)
    np.testing.assert_allclose(back["neck"][:, 0], np.degrees(0.05), atol=1e-3)
    np.testing.assert_allclose(back["neck"][-1, 1], np.degrees(0.2 * 29 / 30), atol=1e-3)


def test_arkit_fps_resamples(tmp_path):
    take, out = write_take(tmp_path / "take.csv"), tmp_path / "a.usda"
    assert main(["anim", "--arkit", str(take), "--fps", "24", "-o", str(out)]) == 0
    back = read_animation(out)
    assert back["fps"] == 24.0
    assert len(back["frames"]) == int(np.floor(29 / 30 * 24)) + 1


def test_arkit_without_head_columns_leaves_the_neck(tmp_path):
    take, out = write_take(tmp_path / "take.csv", head=False), tmp_path / "a.usda"
    assert main(["anim", "--arkit", str(take), "-o", str(out)]) == 0
    text = out.read_text()
    assert "lw:jaw:open.timeSamples" in text and "lw:gaze.timeSamples" in text
    assert "lw:neck:rotate.timeSamples" not in text


def test_arkit_lost_rows_are_reported(tmp_path, capsys):
    take = write_take(tmp_path / "take.csv", lost_row=True)
    assert main(["anim", "--arkit", str(take), "-o", str(tmp_path / "a.usda")]) == 0
    assert "tracking-lost" in capsys.readouterr().err


@pytest.mark.parametrize("extra, needle", [
    (["--say", "hi"], "--arkit: expected no other animation source, got --say"),
    (["--duration", "2"], "--duration"),
    (["--fps", "0"], "--fps: expected > 0"),
])
def test_arkit_usage_errors(extra, needle, tmp_path, capsys):
    take = write_take(tmp_path / "take.csv")
    out = tmp_path / "a.usda"
    assert main(["anim", "--arkit", str(take), *extra, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert needle in err and "Traceback" not in err
    assert not out.exists()


def test_arkit_missing_or_bad_file(tmp_path, capsys):
    assert main(["anim", "--arkit", str(tmp_path / "no.csv"), "-o",
                 str(tmp_path / "a.usda")]) == 2
    assert "no.csv@" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("Frame,EyeBlinkLeft\n1,0.5\n")
    assert main(["anim", "--arkit", str(bad), "-o", str(tmp_path / "a.usda")]) == 2
    assert "Timecode" in capsys.readouterr().err


@pytest.mark.skipif(not SAMPLES.is_dir(), reason="/work/shared samples not available")
def test_arkit_sample_take(tmp_path):
    take = sorted(SAMPLES.glob("*.csv"))[0]
    out = tmp_path / "sample.usda"
    assert main(["anim", "--arkit", str(take), "-o", str(out)]) == 0
    back = read_animation(out)
    assert len(back["frames"]) > 100
    acts = np.stack(list(back["muscles"].values()))
    assert np.all((acts >= 0.0) & (acts <= 1.0)) and acts.max() > 0.1
    # this take has head columns, all zero (head tracking off): an authored, still neck
    assert "lw:neck:rotate.timeSamples" in out.read_text()
    np.testing.assert_allclose(back["neck"], 0.0, atol=1e-6)
    assert np.ptp(back["gaze"][:, 1]) > 1.0          # the eyes move (eyeLook* shapes)
    assert np.ptp(back["jaw"]) > 0.5
