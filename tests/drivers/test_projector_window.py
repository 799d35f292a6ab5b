"""The pygame projector window: error paths everywhere, drawing with SDL's dummy video driver."""

import sys

import numpy as np
import pytest

from drivers.errors import DeviceError
from drivers.projector_window import WindowProjector, check_display_environment


def test_no_display_on_linux_is_a_clear_error():
    with pytest.raises(DeviceError, match="no display: run on the machine attached to the projector, or set DISPLAY"):
        check_display_environment({}, "linux")


def test_display_environment_accepted():
    check_display_environment({"DISPLAY": ":0"}, "linux")
    check_display_environment({"WAYLAND_DISPLAY": "wayland-0"}, "linux")
    check_display_environment({"SDL_VIDEODRIVER": "kmsdrm"}, "linux")     # console, no X
    check_display_environment({}, "win32")


def test_opening_without_a_display_fails_before_touching_sdl(monkeypatch):
    pytest.importorskip("pygame")
    for var in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(sys, "platform", "linux")
    with pytest.raises(DeviceError, match="no display"):
        WindowProjector().open()


def test_missing_pygame_says_how_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "pygame", None)          # makes 'import pygame' fail
    with pytest.raises(DeviceError, match=r"pip install 'scanner\[projector\]'"):
        WindowProjector().open()


def test_bad_arguments():
    with pytest.raises(ValueError, match="both width and height"):
        WindowProjector(width=800)
    with pytest.raises(ValueError, match="display"):
        WindowProjector(display=-1)
    with pytest.raises(DeviceError, match="known once the window is open"):
        _ = WindowProjector().resolution


@pytest.fixture
def dummy_video(monkeypatch):
    pytest.importorskip("pygame")
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")          # SDL's headless driver: one 1024x768 display


def test_shows_grey_and_rgb_images_full_screen(dummy_video):
    with WindowProjector() as proj:
        w, h = proj.resolution
        assert (w, h) == (1024, 768)
        grey = (np.arange(w, dtype=np.uint16)[None, :].repeat(h, 0) % 256).astype(np.uint8)
        proj.show(grey)
        shown = proj.read_back()
        np.testing.assert_array_equal(shown[..., 0], grey)
        np.testing.assert_array_equal(shown[..., 2], grey)
        rgb = np.zeros((h, w, 3), np.uint8)
        rgb[..., 1] = 200
        rgb[: h // 2, :, 0] = 50
        proj.show(rgb)
        np.testing.assert_array_equal(proj.read_back(), rgb)
        proj.blank()
        assert proj.read_back().max() == 0
    assert not proj.is_open


def test_wrong_image_shape_is_rejected(dummy_video):
    with WindowProjector() as proj, pytest.raises(ValueError, match="shape"):
        proj.show(np.zeros((10, 10), np.uint8))


def test_display_out_of_range_lists_displays(dummy_video):
    with pytest.raises(DeviceError, match=r"display 3 does not exist; displays: 0: 1024x768"):
        WindowProjector(display=3).open()


def test_resolution_other_than_the_display_setting(dummy_video):
    with pytest.raises(DeviceError, match="is set to 1024x768, not 1920x1080"):
        WindowProjector(width=1920, height=1080).open()


def test_vsync_where_the_display_offers_it(dummy_video, monkeypatch):
    """SDL's dummy driver has no renderer to present with vsync: the window says so and still shows."""
    import logging

    import pygame
    records = []
    monkeypatch.setattr(logging.getLogger("drivers.projector_window"), "warning",
                        lambda msg, *a: records.append(msg % a))
    with WindowProjector() as proj:
        assert proj.vsync is False
        proj.show(np.full((768, 1024), 7, np.uint8))
        assert proj.read_back().max() == 7
    assert len(records) == 1 and "no vsync" in records[0] and "tear" in records[0]
    asked = []
    real = pygame.display.set_mode

    def set_mode(size, flags=0, depth=0, display=0, vsync=0):   # a display that offers it
        asked.append((bool(flags & pygame.SCALED), vsync))
        return real(size, flags & ~pygame.SCALED, display=display)
    monkeypatch.setattr(pygame.display, "set_mode", set_mode)
    with WindowProjector() as proj:
        assert proj.vsync is True
    assert asked == [(True, 1)]
