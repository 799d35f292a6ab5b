"""A projector driven as a borderless full-screen window, through pygame (SDL2).

The projector is a display of the computer; SDL2 opens a full-screen window
without decorations on the chosen display and shows each pattern with a
buffer flip. pygame is an optional extra (``pip install 'scanner[projector]'``)
and is imported only when the window opens.

Presentation: the window asks SDL for vsync (``vsync=1`` with ``SCALED``, an SDL
renderer that presents at the display's refresh), so each pattern replaces the
previous one whole, between two refreshes; where the display or driver offers
no vsync (SDL cannot create such a renderer) it falls back to a plain window
and says so (``vsync`` is then False), and patterns may tear: the latency
calibration (:mod:`scanner.rig_calibration.projector_latency`) checks that the
frames capture keeps show one pattern whole.

Timing: :meth:`show` returns after ``pygame.display.flip()``, i.e. once the
frame has been handed to the video driver or compositor. The projector shows
it a refresh period or more later (the compositor, the projector's own frame
processing), and a camera frame exposed in between still sees the old
pattern. That delay, counted in camera frames, is measured by
:func:`scanner.rig_calibration.projector_latency.measure_latency` and stored in the rig
calibration as ``projector_latency_frames``; capture discards that many frames
after each pattern.

Without a display server on Linux (no ``DISPLAY`` or ``WAYLAND_DISPLAY``, and
no ``SDL_VIDEODRIVER`` chosen, e.g. ``kmsdrm`` on a console) opening fails
with a message saying so, rather than with SDL's own.
"""

from __future__ import annotations

import logging
import os
import sys
import warnings

import numpy as np

from drivers.errors import DeviceError
from drivers.projector import Projector

log = logging.getLogger(__name__)

INSTALL_HINT = "install the projector extra: pip install 'scanner[projector]'"


def import_pygame():
    """pygame, or a :class:`DeviceError` saying how to install it."""
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    # SDL minimises a full-screen window when another window gets the focus; a projector must stay up.
    os.environ.setdefault("SDL_VIDEO_MINIMIZE_ON_FOCUS_LOSS", "0")
    try:
        import pygame
    except ImportError:
        raise DeviceError(f"the projector window needs pygame, which is not installed; {INSTALL_HINT}") from None
    return pygame


def check_display_environment(environ: dict | None = None, platform: str | None = None) -> None:
    """Raise :class:`DeviceError` when a Linux session has no display to open a window on."""
    env = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if not platform.startswith("linux") or env.get("SDL_VIDEODRIVER"):
        return
    if not env.get("DISPLAY") and not env.get("WAYLAND_DISPLAY"):
        raise DeviceError("no display: run on the machine attached to the projector, or set DISPLAY "
                          "(e.g. DISPLAY=:0 when logged in over ssh)")


def display_sizes() -> list[tuple[int, int]]:
    """``(width, height)`` of each display SDL sees (initialises pygame's display module)."""
    pygame = import_pygame()
    check_display_environment()
    try:
        pygame.display.init()
    except pygame.error as e:
        raise DeviceError(f"cannot open the display ({e}); run on the machine attached to the projector, "
                          f"or set DISPLAY") from None
    return [tuple(int(v) for v in s) for s in pygame.display.get_desktop_sizes()]


class WindowProjector(Projector):
    """A projector attached as a display, shown through a borderless full-screen window.

    Parameters
    ----------
    display : int
        Index of the display the projector is (0 is the primary one).
    width, height : int, optional
        The projector's native resolution; the display must be set to it.
        Default: whatever the display is set to.
    """

    @staticmethod
    def check_available() -> None:
        """Raise a one-line :class:`DeviceError` saying how to install pygame when it is missing."""
        import_pygame()

    def __init__(self, *, display: int = 0, width: int | None = None, height: int | None = None,
                 name: str | None = None) -> None:
        super().__init__(name or f"projector window on display {display}")
        if display < 0:
            raise ValueError(f"display must be >= 0, got {display}")
        if (width is None) != (height is None):
            raise ValueError("give both width and height, or neither")
        self.display = display
        self._size = None if width is None else (int(width), int(height))
        self._pygame = None
        self._screen = None
        #: Whether the window presents in step with the display's refresh (known once open).
        self.vsync: bool | None = None

    def _open(self) -> None:
        sizes = display_sizes()
        pygame = import_pygame()
        try:
            if self.display >= len(sizes):
                listing = ", ".join(f"{i}: {w}x{h}" for i, (w, h) in enumerate(sizes)) or "none"
                raise DeviceError(f"display {self.display} does not exist; displays: {listing}; "
                                  f"choose one of them (is the projector connected and switched on?)")
            native = sizes[self.display]
            if self._size is not None and self._size != native:
                raise DeviceError(f"display {self.display} is set to {native[0]}x{native[1]}, not "
                                  f"{self._size[0]}x{self._size[1]}; set it to the projector's native "
                                  f"resolution in the system's display settings, or omit width/height")
            self._screen, self.vsync = self._set_mode(pygame, native)
            pygame.display.set_caption("scanner projector")
            pygame.mouse.set_visible(False)
        except BaseException:
            pygame.display.quit()
            raise
        self._pygame = pygame
        self._size = tuple(int(v) for v in self._screen.get_size())
        log.info("%s: %dx%d full screen", self.name, *self._size)

    def _set_mode(self, pygame, size: tuple[int, int]):
        """The full-screen window, with vsync where the display offers it (else without, said once)."""
        flags = pygame.NOFRAME | pygame.FULLSCREEN
        why = None
        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                screen = pygame.display.set_mode(size, flags | pygame.SCALED, display=self.display, vsync=1)
            # pygame falls back to SDL's software renderer, which cannot wait for the refresh, with a warning.
            why = next((str(w.message) for w in caught if "renderer" in str(w.message)), None)
            if why is None:
                return screen, True
        except pygame.error as e:
            why, screen = str(e), None
        log.warning("%s: the display offers no vsync here (%s); patterns may tear: the latency "
                    "calibration checks that captured frames show one pattern whole", self.name, why)
        if screen is None:
            screen = pygame.display.set_mode(size, flags, display=self.display)
        return screen, False

    def _close(self) -> None:
        super()._close()
        if self._pygame is not None:
            self._pygame.display.quit()
        self._pygame = None
        self._screen = None

    def _resolution(self) -> tuple[int, int]:
        if self._size is None:
            raise DeviceError(f"{self.name}: the resolution is known once the window is open "
                              f"(or give width and height)")
        return self._size

    def _show(self, image: np.ndarray) -> None:
        pygame = self._pygame
        rgb = image if image.ndim == 3 else np.repeat(image[..., None], 3, axis=2)
        rgb = np.ascontiguousarray(rgb)
        h, w = rgb.shape[:2]
        surface = pygame.image.frombuffer(rgb.tobytes(), (w, h), "RGB")
        self._screen.blit(surface, (0, 0))
        pygame.display.flip()
        pygame.event.pump()                       # keep the window responsive to the window manager

    def read_back(self) -> np.ndarray:
        """What the window's buffer holds now, as (H, W, 3) RGB (for tests and checks)."""
        self._require_open()
        return np.ascontiguousarray(self._pygame.surfarray.array3d(self._screen).transpose(1, 0, 2))
