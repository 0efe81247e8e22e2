"""Speech audio: espeak-ng synthesis, speech detection in WAVs, alignment (lw_usd.anim.audio)."""

from __future__ import annotations

import shutil
import sys
import wave
from pathlib import Path

import numpy as np
import pytest

import lw_usd.anim.script as script_mod
from lw_usd.anim import compile_script, make_performance
from lw_usd.anim.audio import (
    align_timeline,
    read_wav,
    relocate_audio,
    speech_segments,
    speech_span,
    synthesize_speech,
    wav_duration,
)
from lw_usd.anim.performance import AudioRef
from lw_usd.anim.phonemes import text_to_timeline
from lw_usd.anim.speech import make_speech
from lw_usd.anim.timing import AnimationWarning, PhoneTimeline
from lw_usd.errors import AnimationError, OutputError

ESPEAK = shutil.which("espeak-ng")
needs_espeak = pytest.mark.skipif(ESPEAK is None, reason="espeak-ng is not installed")
RATE = 16000
#: (start, end) seconds of the tone bursts of tone_wav
BURSTS = ((0.30, 0.80), (1.00, 1.40))


def write_wav(path: Path, x: np.ndarray, rate: int = RATE, width: int = 2,
              channels: int = 1) -> Path:
    """Write float samples in [-1, 1] as integer PCM (``x`` (n,) or (n, channels))."""
    x = np.asarray(x, np.float64).reshape(len(x), -1)
    if width == 1:
        data = np.round(x * 127 + 128).astype(np.uint8).tobytes()
    elif width == 3:
        v = np.round(x * (2**23 - 1)).astype(np.int32).reshape(-1)
        data = np.stack([v & 255, (v >> 8) & 255, (v >> 16) & 255], 1).astype(np.uint8).tobytes()
    else:
        data = np.round(x * (2 ** (8 * width - 1) - 1)).astype(f"<i{width}").tobytes()
    with wave.open(str(path), "wb") as w:
        w.setnchannels(channels)
        w.setsampwidth(width)
        w.setframerate(rate)
        w.writeframes(data)
    return path


def tone_samples(total: float = 1.75, bursts=BURSTS, noise_db: float = -60.0,
                 seed: int = 0) -> np.ndarray:
    """A 220 Hz tone (with a 3 Hz tremolo) in ``bursts``, over seeded background noise."""
    t = np.arange(int(total * RATE)) / RATE
    x = np.zeros_like(t)
    for a, b in bursts:
        on = (t >= a) & (t < b)
        x[on] = 0.5 * np.sin(2 * np.pi * 220 * t[on]) * (0.6 + 0.4 * np.cos(2 * np.pi * 3 * t[on]))
    rng = np.random.default_rng(seed)
    return x + 10 ** (noise_db / 20) * rng.standard_normal(t.size)


@pytest.fixture
def tone_wav(tmp_path) -> Path:
    return write_wav(tmp_path / "line.wav", tone_samples())


# ------------------------------------------------------------------ detection


def test_span_of_a_tone_with_silences(tone_wav):
    onset, offset = speech_span(tone_wav)
    assert onset == pytest.approx(0.30, abs=0.006)
    assert offset == pytest.approx(1.40, abs=0.006)
    seg = speech_segments(tone_wav)
    np.testing.assert_allclose(seg, BURSTS, atol=0.006)


def test_span_ignores_clicks_noise_and_short_gaps(tmp_path):
    x = tone_samples(bursts=((0.30, 0.60), (0.64, 0.90)), noise_db=-45.0)
    x[int(0.1 * RATE)] = 0.9                       # a click in the leading silence
    seg = speech_segments(write_wav(tmp_path / "n.wav", x))
    np.testing.assert_allclose(seg, [[0.30, 0.90]], atol=0.006)  # 40 ms gap bridged


def test_span_from_samples_matches_file(tone_wav):
    x, rate = read_wav(tone_wav)
    assert speech_span((x, rate)) == speech_span(tone_wav)
    assert wav_duration(tone_wav) == pytest.approx(1.75)


@pytest.mark.parametrize("width, channels", [(1, 1), (3, 1), (4, 1), (2, 2)])
def test_read_wav_sample_formats(tmp_path, width, channels):
    x = tone_samples()
    data = np.stack([x, x], 1) if channels == 2 else x
    back, rate = read_wav(write_wav(tmp_path / "f.wav", data, width=width, channels=channels))
    assert rate == RATE and back.shape == x.shape
    np.testing.assert_allclose(back, x, atol=1.5 / 2 ** (8 * width - 1) + 1e-9)
    assert speech_span((back, rate)) == pytest.approx((0.30, 1.40), abs=0.006)


def test_silent_or_bad_wav_raises(tmp_path):
    with pytest.raises(AnimationError, match=r"@.*quiet\.wav@: expected speech"):
        speech_span(write_wav(tmp_path / "quiet.wav", np.zeros(RATE)))
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"RIFF0000WAVEnope")
    with pytest.raises(AnimationError, match=r"@.*bad\.wav@: expected a PCM WAV"):
        read_wav(bad)
    with pytest.raises(AnimationError, match="no such file"):
        speech_span(tmp_path / "missing.wav")


# ------------------------------------------------------------------ alignment


def test_align_matches_phrases_to_voiced_chunks():
    tl = text_to_timeline("Hello there, how are you?")
    out = align_timeline(tl, np.array(BURSTS))
    assert out.labels == tl.labels
    sil = out.labels.index("sil")
    assert out.starts[0] == pytest.approx(0.30) and out.ends[-1] == pytest.approx(1.40)
    assert out.starts[sil] == pytest.approx(0.80) and out.ends[sil] == pytest.approx(1.00)
    assert np.all(np.diff(out.starts) > 0) and np.all(out.ends > out.starts)


def test_align_falls_back_to_a_linear_stretch():
    tl = text_to_timeline("Hello there, how are you?")
    out = align_timeline(tl, np.array([[0.2, 1.6]]))  # one chunk for two phrases
    a, b = tl.starts[0], tl.ends[-1]
    expect = 0.2 + (tl.starts - a) * (1.4 / (b - a))
    np.testing.assert_allclose(out.starts, expect)
    assert out.ends[-1] == pytest.approx(1.6)
    # implausible phrase stretches (a 10x mismatch) also fall back to the linear stretch
    odd = align_timeline(tl, np.array([[0.2, 0.25], [0.4, 1.6]]))
    assert odd.starts[tl.labels.index("sil")] != pytest.approx(0.25)
    assert odd.ends[-1] == pytest.approx(1.6) and odd.starts[0] == pytest.approx(0.2)


def test_align_keeps_leading_silence_length():
    tl = PhoneTimeline(np.array([0.0, 0.2, 0.3]), np.array([0.2, 0.3, 0.5]),
                       ("sil", "AA", "B"))
    out = align_timeline(tl, np.array([[1.0, 1.6]]))
    np.testing.assert_allclose(out.starts, [0.8, 1.0, 1.2])
    np.testing.assert_allclose(out.ends, [1.0, 1.2, 1.6])


@pytest.mark.parametrize("lead", [0.02, 0.04, 0.06])
def test_first_viseme_leads_the_measured_onset(tone_wav, lead):
    onset, offset = speech_span(tone_wav)
    sp = make_speech("Hello there, how are you?", start=0.5, lead=lead, audio=tone_wav)
    assert sp.audio == AudioRef(str(tone_wav), pytest.approx(0.5 - onset))
    heard = sp.audio.offset + onset                # the onset on the performance clock
    first = next(s for s, lab in zip(sp.visemes.starts, sp.visemes.labels) if lab != "sil")
    assert sp.phones.starts[0] == pytest.approx(heard)
    assert sp.phones.ends[-1] == pytest.approx(sp.audio.offset + offset)
    assert 0.02 - 1e-9 <= heard - (first - lead) <= 0.06 + 1e-9  # shown 20-60 ms early
    # and the mouth curves really are the audio-timed ones moved `lead` earlier
    ref = make_speech("Hello there, how are you?", start=0.5, lead=0.04, audio=tone_wav)
    jaw, jaw_ref = sp.tracks[-1], ref.tracks[-1]
    t = jaw.times[(jaw.times > 0.6) & (jaw.times < 1.5)]
    np.testing.assert_allclose(np.interp(t, jaw.times, jaw.values),
                               np.interp(t + lead - 0.04, jaw_ref.times,
                                         jaw_ref.values), atol=0.15)


def test_audio_needs_a_lead_of_20_to_60_ms(tone_wav):
    with pytest.raises(AnimationError, match="0.02..0.06"):
        make_speech("Hello", audio=tone_wav, lead=0.0)


def test_timing_file_times_are_times_in_the_wav(tone_wav):
    tl = PhoneTimeline(np.array([0.3, 0.5]), np.array([0.5, 0.8]), ("AA", "M"))
    sp = make_speech(tl, start=1.0, audio=tone_wav)
    assert sp.audio.offset == 1.0 and sp.phones.starts[0] == pytest.approx(1.3)


def test_relocate_audio(tmp_path):
    ref = AudioRef("audio/line.wav", 0.3)
    assert relocate_audio(ref, tmp_path, tmp_path / "out") == AudioRef("../audio/line.wav", 0.3)
    wav = tmp_path / "line.wav"
    assert relocate_audio(AudioRef(str(wav)), "/elsewhere", tmp_path / "a" / "b").path \
        == "../../line.wav"
    assert relocate_audio(None, tmp_path, tmp_path) is None


# ------------------------------------------------------------------ synthesis


def fake_espeak(tmp_path: Path, body: str) -> Path:
    """An executable stand-in for espeak-ng; ``body`` sees ``out`` (the -w path)."""
    exe = tmp_path / "bin" / "espeak-ng"
    exe.parent.mkdir(exist_ok=True)
    exe.write_text(f"#!{sys.executable}\nimport sys\nargs = sys.argv[1:]\n"
                   f"out = args[args.index('-w') + 1]\ntext = sys.stdin.read()\n{body}\n")
    exe.chmod(0o755)
    return exe


def test_missing_espeak_is_a_clear_error(tmp_path):
    with pytest.raises(AnimationError, match=r"espeak-ng.*got none on PATH"):
        synthesize_speech("Hello", tmp_path / "a.wav", espeak=tmp_path / "no-espeak-ng")
    assert not list(tmp_path.iterdir())


def test_failing_espeak_leaves_no_half_written_wav(tmp_path):
    exe = fake_espeak(tmp_path, "open(out, 'wb').write(b'RIFF')\n"
                                "sys.stderr.write('Error: boom\\n')\nsys.exit(3)")
    with pytest.raises(AnimationError) as info:
        synthesize_speech("Hello", tmp_path / "a.wav", espeak=exe)
    msg = str(info.value)
    assert "-v en-us -s 210 -w" in msg and "status 3" in msg and "Error: boom" in msg
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bin"]


def test_fake_espeak_gets_text_on_stdin(tmp_path):
    exe = fake_espeak(tmp_path, "import wave\nw = wave.open(out, 'wb')\nw.setnchannels(1)\n"
                                "w.setsampwidth(2)\nw.setframerate(8000)\n"
                                "w.writeframes(text.encode() * 10)\nw.close()")
    out = synthesize_speech("-v rm -rf; hello", tmp_path / "a.wav", espeak=exe)
    x, rate = read_wav(out)
    assert rate == 8000 and x.size == len("-v rm -rf; hello") * 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.wav", "bin"]


def test_target_that_is_a_folder_is_refused(tmp_path):
    exe = fake_espeak(tmp_path, "import wave\nw = wave.open(out, 'wb')\nw.setnchannels(1)\n"
                                "w.setsampwidth(2)\nw.setframerate(8000)\n"
                                "w.writeframes(b'1234')\nw.close()")
    (tmp_path / "a.wav").mkdir()
    with pytest.raises(AnimationError, match="expected a writable WAV path"):
        synthesize_speech("Hello", tmp_path / "a.wav", espeak=exe)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.wav", "bin"]


@pytest.mark.parametrize("kwargs, needle", [
    ({"text": "  "}, "expected text"), ({"words_per_minute": 20}, "80..450"),
    ({"voice": "-x"}, "voice"),
])
def test_synthesis_argument_errors(tmp_path, kwargs, needle):
    args = {"text": "Hello", "words_per_minute": 210, "voice": "en-us"} | kwargs
    with pytest.raises(AnimationError, match=needle):
        synthesize_speech(args.pop("text"), tmp_path / "a.wav", **args)


@needs_espeak
def test_espeak_wav_is_written_and_deterministic(tmp_path):
    a = synthesize_speech("Hello there, how are you?", tmp_path / "a.wav")
    b = synthesize_speech("Hello there, how are you?", tmp_path / "b.wav")
    assert a.read_bytes() == b.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.wav", "b.wav"]
    with wave.open(str(a)) as w:
        assert (w.getnchannels(), w.getsampwidth()) == (1, 2)
    onset, offset = speech_span(a)
    assert 0.0 <= onset < 0.1 and 0.8 < offset <= wav_duration(a)
    seg = speech_segments(a)
    assert len(seg) >= 2  # the comma pause is audible
    slow = synthesize_speech("Hello there, how are you?", tmp_path / "c.wav",
                             words_per_minute=120)
    assert wav_duration(slow) > wav_duration(a) + 0.3


@needs_espeak
def test_espeak_failure_names_command_and_message(tmp_path):
    with pytest.raises(AnimationError, match=r"espeak-ng -b 1 -v xx-nope .*does not exist"):
        synthesize_speech("Hello", tmp_path / "a.wav", voice="xx-nope")
    assert not list(tmp_path.iterdir())


# ------------------------------------------------------------------ script and shortcut


def fake_synth(calls: list):
    def synth(text, wav_path, *, voice="en-us", words_per_minute=210.0, espeak=None):
        calls.append((text, Path(wav_path).name, voice, words_per_minute))
        return write_wav(Path(wav_path), tone_samples())
    return synth


def test_script_line_with_a_wav(tmp_path, tone_wav):
    f = tmp_path / "shot.toml"
    f.write_text('duration = 2.0\n[speech]\ntext = "Hello there, how are you?"\n'
                 'start = 0.5\naudio = "line.wav"\n')
    perf = compile_script(f)
    onset, _ = speech_span(tone_wav)
    assert perf.audio == AudioRef("line.wav", pytest.approx(0.5 - onset))
    plain = compile_script({"duration": 2.0, "speech": {"text": "Hello there, how are you?",
                                                       "start": 0.5}})
    assert plain.audio is None
    assert not np.array_equal(perf.jaw, plain.jaw)   # timing follows the recording


def test_script_auto_synthesizes_beside_the_script(tmp_path, monkeypatch):
    calls: list = []
    monkeypatch.setattr(script_mod, "find_espeak", lambda: "/usr/bin/espeak-ng")
    monkeypatch.setattr(script_mod, "synthesize_speech", fake_synth(calls))
    f = tmp_path / "shot.toml"
    f.write_text('[speech]\ntext = "Hi there."\naudio = "auto"\nvoice = "en-gb"\n'
                 'words_per_minute = 180\n')
    perf = compile_script(f)
    assert calls == [("Hi there.", "shot.wav", "en-gb", 180)]
    assert perf.audio.path == "shot.wav" and (tmp_path / "shot.wav").is_file()
    other = tmp_path / "out" / "take.wav"
    other.parent.mkdir()
    perf = compile_script(f, audio_path=other)
    assert perf.audio.path == "out/take.wav" and other.is_file()
    with pytest.raises(OutputError, match=r"refusing to overwrite the input @.*shot\.toml@"):
        compile_script(f, audio_path=f)


def test_script_auto_without_espeak_uses_the_duration_model(tmp_path, monkeypatch):
    monkeypatch.setattr(script_mod, "find_espeak", lambda: None)
    doc = {"duration": 2.0, "speech": {"text": "Hello there."}}
    with pytest.warns(AnimationWarning, match="espeak-ng not found"):
        auto = compile_script({**doc, "speech": {**doc["speech"], "audio": "auto"}},
                              audio_path=tmp_path / "a.wav")
    assert auto.audio is None and not list(tmp_path.iterdir())
    np.testing.assert_array_equal(auto.jaw, compile_script(doc).jaw)


@pytest.mark.parametrize("doc, needle", [
    ({"speech": [{"text": "a", "audio": "auto"}, {"text": "b", "audio": "line.wav"}]},
     r"speech\[1\]\.audio: expected one sound track"),
    ({"audio": "x.wav", "speech": {"text": "a", "audio": "auto"}}, "expected one sound track"),
    ({"speech": {"text": "a", "audio": "missing.wav"}}, "expected 'auto', 'none' or an existing"),
    ({"speech": {"text": "a", "audio": "auto", "lead": 0.0}}, r"speech\.lead: expected 0.02"),
    ({"speech": {"text": "a", "voice": "en us"}}, "voice"),
])
def test_script_audio_errors(tmp_path, tone_wav, doc, needle):
    f = tmp_path / "shot.json"
    import json

    f.write_text(json.dumps({"duration": 1.0, **doc}))
    with pytest.raises(AnimationError, match=needle):
        compile_script(f)


def test_shortcut_passes_audio_options(tmp_path, tone_wav, monkeypatch):
    monkeypatch.chdir(tmp_path)
    perf = make_performance(2.0, say="Hello there, how are you?", speech_audio="line.wav")
    assert perf.audio.path == "line.wav"
    assert perf.audio.offset == pytest.approx(0.3 - speech_span(tone_wav)[0])
    calls: list = []
    monkeypatch.setattr(script_mod, "find_espeak", lambda: "espeak-ng")
    monkeypatch.setattr(script_mod, "synthesize_speech", fake_synth(calls))
    perf = make_performance(2.0, say="Hi.", speech_audio="auto", voice="en-gb",
                            audio_path=tmp_path / "take.wav")
    assert calls == [("Hi.", "take.wav", "en-gb", 210)] and perf.audio.path == "take.wav"
