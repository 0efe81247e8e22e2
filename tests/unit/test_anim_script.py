"""The TOML/JSON script format, its checker and compiler (lw_usd.anim.script)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from lw_usd.anim.channels import MUSCLE_NAMES
from lw_usd.anim.schema import load_script_schema
from lw_usd.anim.script import check_script, compile_script
from lw_usd.errors import AnimationError

SCRIPT = """
version = 1
fps = 24
duration = 3.0
seed = 5
audio = { path = "hello.wav", offset = 0.25 }

[blink]
[breathing]
rate = 12
[saccades]
amplitude = 3.0

[speech]
text = "Hello, bob."
start = 0.25

[[emotion]]
name = "happiness"
intensity = 0.5

[[track]]
channel = "au:2"
interp = "ease"
keys = [[0.0, 0.0], [1.0, 0.8], [2.0, 0.0]]

[[track]]
channel = "neck"
keys = [[0, [0, 0, 0]], [48, [5, 10, 0]]]
units = "frames"

[[track]]
channel = "muscle:Buccinator"
mode = "override"
weight = 1.0
keys = [[0.0, 0.3]]
"""


def write(tmp_path, text, name="shot.toml"):
    f = tmp_path / name
    f.write_text(text)
    return f


def test_compile_toml(tmp_path):
    perf = compile_script(write(tmp_path, SCRIPT))
    assert perf.fps == 24.0 and perf.n_frames == 73
    np.testing.assert_array_equal(perf.frames, np.arange(73))
    assert set(perf.muscles) == set(MUSCLE_NAMES)
    assert perf.audio.path == "hello.wav" and perf.audio.offset == 0.25
    np.testing.assert_allclose(perf.neck[48], [5.0, 10.0, 0.0])
    np.testing.assert_allclose(perf.neck[24], [2.5, 5.0, 0.0])
    assert perf.muscles["FrontalisLateral_L"][24] == pytest.approx(0.8)  # AU2 at 1 s
    np.testing.assert_allclose(perf.muscles["Buccinator_R"], 0.3)  # override wins
    assert perf.jaw.max() > 3.0  # speech opens the jaw
    assert perf.muscles["OrbicularisOculiPalpebral_L"].max() > 0.5  # blinks
    assert np.ptp(perf.gaze) > 0  # saccades
    for arr in (perf.jaw, perf.neck, perf.gaze, *perf.muscles.values()):
        assert arr.dtype == np.float64 and not arr.flags.writeable


def test_json_equivalent_and_deterministic(tmp_path):
    import tomllib

    doc = tomllib.loads(SCRIPT)
    a = compile_script(write(tmp_path, SCRIPT))
    b = compile_script(write(tmp_path, json.dumps(doc), "shot.json"))
    c = compile_script(doc)
    for p in (b, c):
        np.testing.assert_array_equal(a.activation_matrix(), p.activation_matrix())
        np.testing.assert_array_equal(a.gaze, p.gaze)
    doc["seed"] = 6
    d = compile_script(doc)
    assert not np.array_equal(a.gaze, d.gaze)


def test_frame_range_and_custom_resolver():
    seen = {}

    def resolver(channels):
        seen.update(channels)
        return {"Mentalis_L": channels["au:17:L"]}, np.full(len(channels["au:17:L"]), 4.0)

    doc = {"fps": 30, "frames": [10, 20],
           "track": [{"channel": "au:17:L", "keys": [[0.0, 0.6]]},
                     {"channel": "jaw", "keys": [[0.0, 1.0]]}]}
    perf = compile_script(doc, resolver)
    np.testing.assert_array_equal(perf.frames, np.arange(10, 21))
    assert list(seen) == ["au:17:L"]
    np.testing.assert_allclose(perf.muscles["Mentalis_L"], 0.6)
    np.testing.assert_allclose(perf.muscles["Mentalis_R"], 0.0)
    np.testing.assert_allclose(perf.jaw, 5.0)  # resolver 4 + track 1


def test_duration_is_inferred():
    perf = compile_script({"fps": 10, "track": [{"channel": "jaw", "keys": [[0, 0], [2.0, 5]]}]})
    assert perf.n_frames == 21


def test_schema_file_is_valid_json_with_defs():
    schema = load_script_schema()
    assert schema["type"] == "object" and "track" in schema["$defs"]


BASE = {"fps": 24, "duration": 1.0}
ERRORS = [
    ({**BASE, "colour": 1}, r"colour: expected one of the keys", "unknown top-level key"),
    ({**BASE, "fps": -1}, r"fps: expected a number > 0, got -1", "bad fps"),
    ({**BASE, "duration": "long"}, r"duration: expected seconds", "wrong type"),
    ({**BASE, "track": [{"channel": "jaw"}]}, r"track\[0\]: expected key 'keys'", "missing"),
    ({**BASE, "track": [{"channel": "au:12", "keys": [[0, 0], [1, "x"]]}]},
     r"track\[0\]\.keys\[1\]\[1\]: expected", "value not a number"),
    ({**BASE, "track": [{"channel": "smile", "keys": [[0, 0]]}]},
     r"track\[0\]\.channel: expected", "bad channel"),
    ({**BASE, "track": [{"channel": "muscle:Smiler_L", "keys": [[0, 0]]}]},
     r"track\[0\]\.channel: expected a muscle name", "unknown muscle"),
    ({**BASE, "track": [{"channel": "emotion:glee", "keys": [[0, 0]]}]},
     r"track\[0\]\.channel: expected 'emotion:<name>'", "unknown emotion"),
    ({**BASE, "track": [{"channel": "jaw", "keys": [[1, 0], [0.5, 1]]}]},
     r"track\[0\]\.keys\[1\]\[0\]: expected a time after 1, got 0.5", "unsorted"),
    ({**BASE, "track": [{"channel": "neck", "keys": [[0, [1, 2]]]}]},
     r"track\[0\]\.keys\[0\]\[1\]: expected a list of 3 numbers", "vector width"),
    ({**BASE, "track": [{"channel": "jaw", "keys": [[0, 1]], "interp": "cubic"}]},
     r"track\[0\]\.interp: expected one of 'step'", "bad interp"),
    ({**BASE, "speech": {"text": "hi", "timing": "a.tsv"}},
     r"speech: expected exactly one of 'text' or 'timing', got both", "text and timing"),
    ({**BASE, "speech": {"timing": "missing.tsv"}}, r"speech\.timing: expected an existing",
     "missing timing file"),
    ({**BASE, "emotion": [{"name": "joy", "intensity": 1}]},
     r"emotion\[0\]\.name: expected one of 'happiness'", "bad emotion"),
    ({**BASE, "emotion": [{"name": "fear"}]}, r"emotion\[0\]: expected exactly one of 'keys'",
     "no intensity"),
    ({**BASE, "emotion": [{"valence": [[0, 1]]}]}, r"emotion\[0\]: expected both 'valence'",
     "half of valence/arousal"),
    ({"fps": 24, "frames": [10, 2]}, r"frames: expected \[first, last\]", "reversed frames"),
    ({"fps": 24, "duration": 1, "frames": [0, 2]}, r"expected either duration or frames",
     "both duration and frames"),
    ({"fps": 24}, r"duration: expected 'duration' or 'frames'", "nothing to infer"),
    ({**BASE, "blink": "yes"}, r"blink: expected", "bad toggle"),
    ({**BASE, "audio": {"offset": 1}}, r"audio: expected", "audio without path"),
    ({**BASE, "track": [{"channel": "au:99", "keys": [[0, 1]]}]},
     r"channel 'au:99': expected an AU of the table", "AU unknown to the resolver"),
    # JSON (and TOML) read nan and inf: a key that took one used to fail deep inside (a
    # ValueError traceback from speech.start = nan) or name the track it fed, not the key
    ({**BASE, "speech": {"text": "hi", "start": float("nan")}},
     r"speech\.start: expected a finite number, got nan", "nan"),
    ({**BASE, "track": [{"channel": "jaw", "keys": [[0, 0], [float("inf"), 1]]}]},
     r"track\[0\]\.keys\[1\]\[0\]: expected a finite number, got inf", "inf"),
]


@pytest.mark.parametrize(("doc", "match", "reason"), ERRORS, ids=[e[2] for e in ERRORS])
def test_script_errors_name_file_and_key_path(tmp_path, doc, match, reason):
    f = write(tmp_path, json.dumps(doc), "bad.json")
    with pytest.raises(AnimationError, match=match) as info:
        compile_script(f)
    assert f"@{f}@" in str(info.value)


def test_toml_syntax_error_names_the_file(tmp_path):
    f = write(tmp_path, "fps = = 3\n")
    with pytest.raises(AnimationError, match=r"shot\.toml@: expected TOML.*line 1"):
        check_script(f)


def test_missing_file():
    with pytest.raises(AnimationError, match=r"@nowhere\.toml@: expected a readable"):
        check_script("nowhere.toml")


def test_several_utterances():
    doc = {"fps": 24, "duration": 4.0, "blink": True,
           "speech": [{"text": "Bob.", "start": 0.2}, {"text": "Mama!", "start": 2.5}]}
    perf = compile_script(doc)
    press = perf.muscles["Mentalis_L"]
    t = perf.times
    assert press[(t > 0.1) & (t < 0.5)].max() > 0.3  # B of "Bob"
    assert press[(t > 2.4) & (t < 3.2)].max() > 0.3  # M of "Mama"
    assert press[(t > 1.2) & (t < 2.2)].max() < 0.05  # quiet in between
    with pytest.raises(AnimationError, match=r"speech\[1\]: expected exactly one"):
        compile_script({**doc, "speech": [{"text": "a"}, {}]})


def test_speech_cut_by_the_duration_is_said(tmp_path):
    """A line that runs past the last frame loses its end: one warning says how much (it was
    cut silently); a line within the take says nothing."""
    from lw_usd.anim.timing import AnimationWarning

    f = write(tmp_path, 'duration = 0.5\n[speech]\ntext = "a much longer line than this"\n')
    with pytest.warns(AnimationWarning, match=r"the speech ends at \d+\.\d\d s, after the last "
                      r"frame \(0\.50 s\): its last \d+\.\d\d s are cut"):
        compile_script(f)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error", AnimationWarning)
        compile_script({"duration": 3.0, "speech": {"text": "short"}})


def test_speech_from_timing_file(tmp_path):
    (tmp_path / "cues.tsv").write_text("0.0\tX\n0.2\tA\n0.4\tD\n0.8\tX\n1.0\tX\n")
    f = write(tmp_path, 'fps = 50\nduration = 1.0\n[speech]\ntiming = "cues.tsv"\nlead = 0.0\n')
    perf = compile_script(f)
    t = perf.times
    assert perf.jaw[np.argmin(np.abs(t - 0.6))] > 8.0  # D = wide open
    assert perf.muscles["OrbicularisOrisUpper_L"][np.argmin(np.abs(t - 0.3))] > 0.6  # A closed
