import os

import pytest

# No test may need a display or a sound card.
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

from sandbox.core.scene import load_scene  # noqa: E402


@pytest.fixture(scope="session")
def smoke_scene():
    return load_scene("smoke")


def write_scene(tmp_path, text, name="scene.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path
