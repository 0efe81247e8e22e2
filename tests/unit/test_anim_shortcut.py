"""make_performance (the ``lw anim --duration`` shortcut) and the import boundary."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from lw_usd.anim.script import compile_script
from lw_usd.anim.shortcut import make_performance, parse_emotion_option, shortcut_script
from lw_usd.errors import AnimationError


def test_shortcut_equals_its_script():
    kw = dict(fps=24, blink=True, say="Hello there.", emotions=[("happiness", 0.5)], seed=4)
    a = make_performance(3.0, **kw)
    b = compile_script(shortcut_script(3.0, **kw))
    np.testing.assert_array_equal(a.activation_matrix(), b.activation_matrix())
    np.testing.assert_array_equal(a.jaw, b.jaw)
    assert a.n_frames == 73


def test_shortcut_is_deterministic_and_seed_dependent():
    a = make_performance(4.0, seed=1)
    b = make_performance(4.0, seed=1)
    c = make_performance(4.0, seed=2)
    np.testing.assert_array_equal(a.gaze, b.gaze)
    assert not np.array_equal(a.gaze, c.gaze)


def test_shortcut_content():
    idle = make_performance(10.0, seed=3, say=None)
    assert idle.jaw.max() < 1.0  # only breathing
    assert idle.muscles["OrbicularisOculiPalpebral_L"].max() > 0.5  # a blink in 10 s
    talk = make_performance(4.0, seed=3, say="Bob saw a big car.", emotions=[("sadness", 0.8)])
    assert talk.jaw.max() > 5.0
    assert talk.muscles["DepressorAnguliOris_L"].max() > 0.2  # sadness AU15
    still = make_performance(2.0, blink=False, saccades=False, breathing=False, swallow=False)
    assert np.all(still.activation_matrix() == 0) and np.all(still.gaze == 0)


@pytest.mark.parametrize(
    ("text", "expected"), [("happiness:0.7", ("happiness", 0.7)), ("Fear", ("fear", 1.0))]
)
def test_parse_emotion_option(text, expected):
    assert parse_emotion_option(text) == expected


@pytest.mark.parametrize("text", ["glee:0.5", "anger:2", "anger:much"])
def test_parse_emotion_option_errors(text):
    with pytest.raises(AnimationError, match="--emotion"):
        parse_emotion_option(text)


def test_anim_never_imports_pxr():
    code = (
        "import sys; sys.modules['pxr'] = None\n"
        "import importlib, pkgutil, lw_usd.anim as a\n"
        "for m in pkgutil.iter_modules(a.__path__):\n"
        "    importlib.import_module('lw_usd.anim.' + m.name)\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"
