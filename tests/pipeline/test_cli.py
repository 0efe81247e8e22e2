"""The ``lw`` CLI contract: help, version, usage errors exit 2 with one line, lazy imports."""

from __future__ import annotations

import subprocess
import sys

import pytest

from pipeline.cli import STAGES, main


def test_help_lists_every_stage(capsys):
    assert main(["--help"]) == 0
    out = capsys.readouterr().out
    for name in STAGES:
        assert name in out


@pytest.mark.parametrize("stage", sorted(STAGES))
def test_each_stage_help_reads_as_text(stage, capsys):
    """A stage's --help describes it in a sentence: no reST markup from its docstring."""
    with pytest.raises(SystemExit) as done:                      # argparse's help action
        main([stage, "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert "``" not in out and f"usage: lw {stage}" in out
    description = out.split("\n\n")[1].strip()
    assert description[:1].isupper() and not description.startswith("lw ")


def test_version(capsys):
    import lw_usd

    assert main(["--version"]) == 0
    assert lw_usd.__version__ in capsys.readouterr().out


def test_help_is_lazy():
    code = ("import sys; from pipeline.cli import main; main(['--help']); "
            "assert 'numpy' not in sys.modules and 'pxr' not in sys.modules, "
            "sorted(m for m in sys.modules if m in ('numpy', 'pxr'))")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


@pytest.mark.parametrize("argv, needle", [
    (["bogus"], "unknown command"),
    (["--bogus"], "unknown option"),
    ([], "usage"),
    (["anim", "-o", "x.usda"], "give an animation SCRIPT or --duration"),
    (["anim", "--duration", "1", "--emotion", "joy", "-o", "x.usda"], "happiness"),
    (["anim", "--duration", "-1", "-o", "x.usda"], "duration"),
    (["anim", "--duration", "1", "--seed", "-1", "-o", "x.usda"],
     "lw anim: error: --seed: expected an integer >= 0, got -1"),
    (["anim", "--duration", "1", "--head-prim", "Head", "-o", "x.usda"],
     "lw anim: error: --head-prim: expected an absolute prim path such as '/Head', got 'Head'"),
    (["anim", "missing.toml", "-o", "x.usda"], "@missing.toml@"),
    (["preview", "missing.usd", "-o", "x.png"], "missing.usd"),
    (["bake", "missing.usda", "-o", "x.usd"], "missing.usda"),
    (["bake", "--chunk", "0", "missing.usda", "-o", "x.usd"], "--chunk"),
    # a tessellation density past a head's own limit (999: ~27 million vertices a frame; the
    # rig bake used to run out of memory)
    (["bake", "missing.usda", "-o", "x.usd", "--samples", "999"], "in 1..256"),
    (["blendshapes", "missing.usda", "-o", "x.usd", "--samples", "999"], "in 1..256"),
    (["head", "new", "-o", "x.usda", "--samples", "999"], "in 1..256"),
    # a take past MAX_FRAMES (it used to compile for hours)
    (["anim", "--duration", "1e7", "-o", "x.usda"], "expected at most 1,000,000 frames"),
    (["anim", "--duration", "10", "--fps", "1e5", "-o", "x.usda"], "at most 1,000,000"),
])
def test_user_errors_exit_2_with_one_line(argv, needle, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert needle in err
    assert "Traceback" not in err
    assert not list(tmp_path.glob("x.*"))


def test_subprocess_error_has_no_traceback(tmp_path):
    r = subprocess.run([sys.executable, "-m", "pipeline", "anim", "nope.toml", "-o",
                        str(tmp_path / "a.usda")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_anim_shortcut_writes_a_layer(tmp_path, capsys):
    out = tmp_path / "a.usda"
    assert main(["anim", "--duration", "2", "--blink", "--say", "hello", "--emotion",
                 "happiness:0.5", "-o", str(out), "--json"]) == 0
    assert out.is_file()
    assert '"frames": 49' in capsys.readouterr().out
    text = out.read_text()
    assert "ZygomaticMajor_L" in text and "lw:jaw:open.timeSamples" in text


def test_out_of_memory_is_one_line(monkeypatch, capsys):
    from pipeline import cli, info

    def exhausted(argv):
        raise MemoryError("Unable to allocate 2.00 GiB")

    monkeypatch.setattr(info, "main", exhausted)
    assert cli.main(["info", "x.usd"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "lw info: error: out of memory (Unable to allocate 2.00 GiB)" \
        in err and "Traceback" not in err



def test_reading_a_head_imports_no_scipy(small_shot_inputs):
    """``lw validate``, ``lw head list`` and reading a head leave scipy (~0.13 s to import)
    to the code that makes sparse matrices."""
    head = small_shot_inputs[0]
    code = ("import sys; from pipeline.cli import main; "
            f"assert main(['validate', {str(head)!r}]) == 0; "
            "assert main(['head', 'list']) == 0; "
            "from lw_usd.usd import read_head, open_stage; read_head(open_stage("
            f"{str(head)!r})); "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'); "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True)


def test_a_frame_range_may_start_below_zero(small_shot_inputs, tmp_path, capsys):
    """``--frames -2:1`` is a range, not an unknown option ``-2:1`` (argparse takes only plain
    negative numbers as values); the bake and the preview take it so."""
    from pipeline import bake, preview

    args = bake._parser().parse_args(["h.usda", "a.usda", "-o", "s.usd", "--frames", "-2:1"])
    assert args.frames == "-2:1"
    head, anim = small_shot_inputs
    out = tmp_path / "neg.usd"
    assert main(["bake", str(head), str(anim), "-o", str(out), "--frames", "-2:1", "--json",
                 "--quiet"]) == 0
    assert '"first": -2' in capsys.readouterr().out
    assert preview._parser().parse_args([str(out), "-o", "p.png", "--frames", "-2,0"]
                                        ).frames == "-2,0"
    from lw_usd.errors import UsageError

    with pytest.raises(UsageError, match="unrecognized arguments: -x"):     # still an option
        bake._parser().parse_args(["h.usda", "-o", "s.usd", "-x"])
