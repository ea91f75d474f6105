"""Issue 19 class 10: the small ones, each one line naming what is wrong."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

import sandbox as sb
from sandbox.cli import main


def _line(capsys) -> str:
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err, err
    return err


def test_a_scene_path_that_is_not_a_file_says_what_it_is(tmp_path, capsys):
    os.mkfifo(tmp_path / "pipe.toml")
    os.symlink(tmp_path / "b.toml", tmp_path / "a.toml")
    os.symlink(tmp_path / "a.toml", tmp_path / "b.toml")
    os.symlink(tmp_path / "gone.toml", tmp_path / "dangling.toml")
    (tmp_path / "folder.toml").mkdir()
    cases = {tmp_path / "folder.toml": "a directory, not a scene file", tmp_path / "pipe.toml": "a FIFO (named pipe)",
             tmp_path / "a.toml": "a symlink loop", tmp_path / "dangling.toml": "a symlink to a missing file",
             "/dev/zero": "a character device", tmp_path / "absent.toml": "no such scene file"}
    for path, phrase in cases.items():
        assert main(["run", str(path), "--quiet"]) == 2
        line = _line(capsys)
        assert f"{path}: {phrase}" in line, line
    loop = tmp_path / "loop"  # a bare name that is a symlink loop is a path, not an unknown shipped scene
    os.symlink(loop, loop)
    os.chdir(tmp_path)
    assert main(["run", "loop"]) == 2 and "loop: a symlink loop" in _line(capsys)


def test_a_fifo_as_the_scene_never_blocks(tmp_path):
    os.mkfifo(tmp_path / "scene.toml")
    done = subprocess.run([sys.executable, "-m", "sandbox", "run", str(tmp_path / "scene.toml")], capture_output=True,
                          text=True, timeout=30)
    assert done.returncode == 2 and "a FIFO (named pipe), not a scene file" in done.stderr


def test_a_bom_is_named(tmp_path, capsys):
    scene = tmp_path / "bom.toml"
    scene.write_bytes(b"\xef\xbb\xbfseed = 1\n")
    assert main(["run", str(scene)]) == 2
    assert "starts with a byte-order mark (BOM, bytes ef bb bf)" in _line(capsys)


def test_a_huge_bad_value_is_cut(tmp_path, capsys):
    scene = tmp_path / "big.toml"
    scene.write_text('seed = "' + "y" * 900_000 + '"\n', encoding="utf-8")
    assert main(["run", str(scene)]) == 2
    line = _line(capsys)
    assert "…[900001 characters]\": allowed" in line and "allowed: an integer >= 0" in line and len(line) < 300
    with pytest.raises(sb.InputError) as info:
        sb.load_scene("smoke", {"seed": "x" * 10_000_000})
    assert len(str(info.value)) < 300 and "…[10000001 characters]" in str(info.value)
    assert main(["run", "smoke", "--set", "z" * 100_000 + "=1"]) == 2
    line = _line(capsys)
    assert "(--set zzzz" in line and "[100000 characters])" in line and len(line) < 2500


@pytest.mark.parametrize("argv, phrase", [
    (["--fps", "1e-300"], "--fps 1e-300: allowed: at least 0.01 frames per second"),
    (["--fps", "5000"], "--fps 5000: more than one frame per physics step (0.0005 s; at speed 1, at most 2000 frames "
                        "per second); lower --fps or raise --speed"),
    (["--speed", "0.01", "--duration", "0.5"], "--fps 30: more than one frame per physics step (0.0005 s; at speed "
                                               "0.01, at most 20 frames per second)"),
    ([*["smoke"] * 69, "--size", "64x64"], "--size 64x64: 70 panels side by side need 64 pixels each; allowed: a "
                                           "width of at least 4480"),
    (["reverse_buoyancy_light", "--side", "light:intruder.density_ratio=0.2"],
     "--side: panels of one scene, each with its own overrides; allowed: one SCENE with --side (got 2: smoke "
     "reverse_buoyancy_light)"),
    (["--set", "intruder.density_ratio=3", "--side", "light:intruder.density_ratio=0.2"],
     "--side light:intruder.density_ratio=0.2: intruder.density_ratio is given by --set as well"),
])
def test_render_refuses_before_building_anything(tmp_path, capsys, argv, phrase):
    assert main(["render", "smoke", *argv, "--out", str(tmp_path / "v.mp4"), "--quiet"]) == 2
    assert phrase in _line(capsys)
    assert list(tmp_path.iterdir()) == []
