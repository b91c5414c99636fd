"""Drive Blender's real UI from a script, step by step, with simulated events.

Runs inside a real Blender (not the bpy wheel), started by
``tools/blender_tier.py ui SCRIPT`` as::

    xvfb-run -a -s "-screen 0 1280x800x24" \\
        blender --factory-startup --enable-event-simulate --python SCRIPT -- ARGS

A scenario is a generator function taking a :class:`UI`. Each ``yield`` hands
control back to Blender's event loop, so that the events simulated so far are
handled and the screen redrawn, before the next step runs. A step yields

- a number: wait that many seconds (0: the next event-loop pass),
- :func:`until` (a condition polled until true, or the scenario fails), or
- ``yield from`` one of the gesture helpers (:meth:`UI.click`,
  :meth:`UI.drag`, :meth:`UI.press`, ...), which yield between their events.

::

    import os, sys
    sys.path.insert(0, os.path.dirname(__file__))
    from harness import run, until

    def scenario(ui):
        yield from ui.close_splash()
        area, region = ui.view3d()
        yield from ui.press("NUMPAD_0", at=ui.center(region))
        yield until(lambda: ui.region_3d(area).view_perspective == "CAMERA")
        yield from ui.click(*ui.center(region))
        ui.screenshot("camera.png")

    run(scenario)

:func:`run` registers the scenario with ``bpy.app.timers`` and returns at
once (the script must return for Blender to open its window). When the
scenario ends it prints ``TRAPEZE-UI: PASS`` (or ``FAIL`` with the reasons)
and exits Blender: when it passed, after disabling Trapeze (so that errors
in its unregister show in the log, which the host scans) with ``os._exit(0)``
(Blender 4.3's own teardown under software GL crashed now and then after a
pass), or with ``os._exit(1)`` when it failed. A watchdog thread exits 124 if the
scenario hangs.

Errors are collected from everywhere Python code runs: an exception in a step
fails the scenario at once; an exception that Blender itself catches and
prints (an operator's ``execute``/``modal``, a draw callback, a panel, a
timer) goes through ``sys.excepthook``, which the harness wraps, so it is
counted and fails the scenario at its end. ``ui.errors`` lists them.

Coordinates: Blender's window and region coordinates have their origin at the
bottom left. Region coordinates become window coordinates by adding
``region.x, region.y`` (:meth:`UI.to_window`); ``event_simulate`` takes window
coordinates. A screenshot (``import -window root``, the whole X screen, which
the Blender window fills) has its origin at the top left:
:meth:`UI.to_screenshot`.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import subprocess
import sys
import threading
import time
import traceback
from collections.abc import Callable, Generator, Iterator
from typing import Any

import bpy

Step = Generator[Any, None, None]

RESULT_PREFIX = "TRAPEZE-UI:"


class ScenarioFailure(AssertionError):
    """A check in a scenario failed."""


def check(condition: Any, message: str) -> None:
    """Fail the scenario with ``message`` unless ``condition`` is true."""
    if not condition:
        raise ScenarioFailure(message)


class Until:
    """Yielded by a step: poll ``condition`` until true, fail after ``timeout`` s."""

    def __init__(self, condition: Callable[[], Any], timeout: float, interval: float, what: str):
        self.condition = condition
        self.timeout = timeout
        self.interval = interval
        self.what = what
        self.deadline: float | None = None


def until(condition: Callable[[], Any], timeout: float = 10.0, interval: float = 0.05,
          what: str | None = None) -> Until:
    """Wait (without blocking Blender) until ``condition()`` is true."""
    return Until(condition, timeout, interval, what or getattr(condition, "__name__", "condition"))


def script_args(argv: list[str] | None = None) -> list[str]:
    """The arguments after Blender's ``--``."""
    argv = sys.argv if argv is None else argv
    return argv[argv.index("--") + 1:] if "--" in argv else []


def parse_args(argv: list[str] | None = None, known_only: bool = False,
               **extra: dict[str, Any]) -> argparse.Namespace:
    """``--out DIR`` (screenshots; default ``./out/ui``), ``--zip FILE`` (the
    extension to install), ``--timeout S``, plus ``extra`` options given as
    ``name=dict(argparse keyword arguments)``; ``known_only``: ignore the
    options of the scenario's own (what :func:`run` does)."""
    p = argparse.ArgumentParser(prog="blender ... --python SCRIPT --")
    p.add_argument("--out", default=os.path.join(os.getcwd(), "out", "ui"))
    p.add_argument("--zip", default=None)
    p.add_argument("--timeout", type=float, default=300.0)
    for name, kwargs in extra.items():
        p.add_argument("--" + name.replace("_", "-"), **kwargs)
    if known_only:
        return p.parse_known_args(script_args(argv))[0]
    return p.parse_args(script_args(argv))


# Keys typed by :meth:`UI.type_text`: character -> (event type, shift).
_CHAR_KEYS: dict[str, tuple[str, bool]] = {
    " ": ("SPACE", False), ".": ("PERIOD", False), ",": ("COMMA", False),
    "-": ("MINUS", False), "+": ("NUMPAD_PLUS", False), "=": ("EQUAL", False),
    "/": ("SLASH", False), "*": ("NUMPAD_ASTERIX", False), "_": ("MINUS", True),
    ";": ("SEMI_COLON", False), "'": ("QUOTE", False), "\\": ("BACK_SLASH", False),
    "\n": ("RET", False), "\t": ("TAB", False), "(": ("NINE", True), ")": ("ZERO", True),
}
_DIGITS = ["ZERO", "ONE", "TWO", "THREE", "FOUR", "FIVE", "SIX", "SEVEN", "EIGHT", "NINE"]


def _key_for(char: str) -> tuple[str, bool]:
    if char.isascii() and char.isalpha():
        return char.upper(), char.isupper()
    if char.isascii() and char.isdigit():
        return _DIGITS[int(char)], False
    if char in _CHAR_KEYS:
        return _CHAR_KEYS[char]
    raise ValueError(f"no key for {char!r}")


class UI:
    """Helpers for one scenario: finding areas, simulating input, screenshots."""

    def __init__(self, out_dir: str):
        self.out_dir = out_dir
        self.errors: list[str] = []  # Python errors Blender caught and printed
        self.screenshots: list[str] = []
        self.mouse = (0, 0)  # last simulated position, window coordinates
        self.started = time.monotonic()
        self.steps = 0  # event-loop passes the scenario has had
        os.makedirs(out_dir, exist_ok=True)

    def log(self, message: str) -> None:
        """Print ``message`` with the time since the scenario started."""
        print(f"[{time.monotonic() - self.started:7.2f} s] {message}", flush=True)

    # -- where things are ------------------------------------------------
    @property
    def window(self) -> bpy.types.Window:
        return bpy.context.window_manager.windows[0]

    @property
    def screen(self) -> bpy.types.Screen:
        return self.window.screen

    def area(self, type: str = "VIEW_3D") -> bpy.types.Area:
        """The largest area of ``type`` in the window's screen."""
        areas = [a for a in self.screen.areas if a.type == type]
        check(areas, f"no {type} area in screen {self.screen.name!r}")
        return max(areas, key=lambda a: a.width * a.height)

    @staticmethod
    def region(area: bpy.types.Area, type: str = "WINDOW") -> bpy.types.Region:
        regions = [r for r in area.regions if r.type == type]
        check(regions, f"no {type} region in the {area.type} area")
        return max(regions, key=lambda r: r.width * r.height)

    def view3d(self) -> tuple[bpy.types.Area, bpy.types.Region]:
        """The main 3D view's area and its WINDOW region."""
        area = self.area("VIEW_3D")
        return area, self.region(area)

    @staticmethod
    def region_3d(area: bpy.types.Area) -> bpy.types.RegionView3D:
        return area.spaces.active.region_3d

    @staticmethod
    def to_window(region: bpy.types.Region, x: float, y: float) -> tuple[int, int]:
        """Region coordinates (origin bottom left of the region) -> window."""
        return region.x + round(x), region.y + round(y)

    @staticmethod
    def center(region: bpy.types.Region) -> tuple[int, int]:
        """The region's centre, in window coordinates."""
        return region.x + region.width // 2, region.y + region.height // 2

    def to_screenshot(self, x: float, y: float) -> tuple[float, float]:
        """Window coordinates -> screenshot pixel coordinates (origin top left).

        The Blender window fills the X screen (``-screen 0 WxH``), so this is
        a flip of y; a pixel's centre at window (x, y) is screenshot pixel
        (x, H - 1 - y)."""
        return x, self.window.height - 1 - y

    def screenshot_rect(self, *parts: Any) -> tuple[int, int, int, int]:
        """The screenshot pixels (x, y, width, height; origin top left) that
        the areas or regions ``parts`` cover together: for cropping."""
        x0 = min(p.x for p in parts)
        x1 = max(p.x + p.width for p in parts)
        y0 = min(p.y for p in parts)
        y1 = max(p.y + p.height for p in parts)
        H = self.window.height
        return int(x0), int(H - y1), int(x1 - x0), int(y1 - y0)

    def save_layout(self, name: str, **rects: tuple[int, int, int, int]) -> str:
        """Write ``out_dir/name`` (JSON): named screenshot rectangles
        (:meth:`screenshot_rect`) and the screen size, for tools that crop
        the screenshots (``tools/blender_tier.py screenshots``)."""
        import json

        path = os.path.join(self.out_dir, name)
        doc = {"screen": [self.window.width, self.window.height],
               "rects": {k: list(v) for k, v in rects.items()}}
        with open(path, "w", encoding="utf-8") as f:
            json.dump(doc, f, indent=1)
        return path

    def override(self, area: bpy.types.Area | None = None,
                 region: bpy.types.Region | None = None, **kw: Any):
        """``with ui.override(area, region): bpy.ops....`` (the context a
        timer lacks: window, screen, area, region)."""
        if area is not None and region is None:
            region = self.region(area)
        return bpy.context.temp_override(window=self.window, screen=self.screen,
                                         area=area, region=region, **kw)

    def redraw(self) -> None:
        for area in self.screen.areas:
            area.tag_redraw()

    # -- raw events --------------------------------------------------------
    def event(self, type: str, value: str, x: int | None = None, y: int | None = None,
              shift: bool = False, ctrl: bool = False, alt: bool = False,
              unicode: str | None = None) -> bpy.types.Event:
        """One ``window.event_simulate`` at window (x, y) (default: where the
        mouse last was)."""
        if x is None or y is None:
            x, y = self.mouse
        kw: dict[str, Any] = dict(type=type, value=value, x=int(x), y=int(y),
                                  shift=shift, ctrl=ctrl, alt=alt)
        if unicode is not None:
            kw["unicode"] = unicode
        self.mouse = (int(x), int(y))
        return self.window.event_simulate(**kw)

    def _modifiers(self, value: str, shift: bool, ctrl: bool, alt: bool) -> None:
        # The modifier keys themselves (pressed in the order Ctrl, Shift,
        # Alt; released in reverse), so that handlers that track key events,
        # not only the flags of the next event, see them.
        names = {"ctrl": "LEFT_CTRL", "shift": "LEFT_SHIFT", "alt": "LEFT_ALT"}
        keys = [k for on, k in ((ctrl, "ctrl"), (shift, "shift"), (alt, "alt")) if on]
        held = set() if value == "PRESS" else set(keys)
        for k in keys if value == "PRESS" else reversed(keys):
            if value == "PRESS":
                held.add(k)
            else:
                held.discard(k)
            self.event(names[k], value, **{m: m in held for m in ("shift", "ctrl", "alt")})

    # -- gestures (generators: use ``yield from``) -------------------------
    # Every event-loop pass redraws the window, which under Xvfb's software
    # OpenGL takes about 0.3 s at 1280x800. So a click, a key press and typed
    # text queue all their events at once and yield once at the end (Blender
    # handles queued events in order, modal operators included); a drag yields
    # after each move, so that a modal tool sees, and draws, every step.
    # ``wait`` (seconds) paces the events of any gesture one pass apart.

    def _pause(self, wait: float | None) -> Step:
        if wait is not None:
            yield wait

    def move(self, x: int, y: int, steps: int = 1, shift: bool = False,
             ctrl: bool = False, alt: bool = False, wait: float | None = 0.0) -> Step:
        """Move the mouse to window (x, y) in ``steps`` straight-line moves,
        yielding ``wait`` after each (None: queue them all, no yield)."""
        x0, y0 = self.mouse
        for i in range(1, steps + 1):
            t = i / steps
            self.event("MOUSEMOVE", "NOTHING", round(x0 + (x - x0) * t), round(y0 + (y - y0) * t),
                       shift=shift, ctrl=ctrl, alt=alt)
            yield from self._pause(wait)

    def click(self, x: int, y: int, button: str = "LEFTMOUSE", shift: bool = False,
              ctrl: bool = False, alt: bool = False, double: bool = False,
              wait: float | None = None) -> Step:
        """Move to window (x, y), press and release ``button`` there (twice
        for ``double``), holding the given modifiers."""
        yield from self.move(x, y, wait=wait)
        self._modifiers("PRESS", shift, ctrl, alt)
        for _ in range(2 if double else 1):
            self.event(button, "PRESS", x, y, shift=shift, ctrl=ctrl, alt=alt)
            yield from self._pause(wait)
            self.event(button, "RELEASE", x, y, shift=shift, ctrl=ctrl, alt=alt)
            yield from self._pause(wait)
        self._modifiers("RELEASE", shift, ctrl, alt)
        yield 0.0

    def drag(self, x0: int, y0: int, x1: int, y1: int, steps: int = 8,
             button: str = "LEFTMOUSE", shift: bool = False, ctrl: bool = False,
             alt: bool = False, hold: Callable[[], Step] | None = None,
             wait: float | None = 0.0) -> Step:
        """Press at window (x0, y0), move in ``steps`` to (x1, y1), release.

        ``hold``, if given, is a generator function run (``yield from``) just
        before the release, with the button still down: for a screenshot of
        what a drag shows (a magnifier, a live solve). Modifiers are held from
        before the press to after the release."""
        yield from self.move(x0, y0, wait=None)
        self._modifiers("PRESS", shift, ctrl, alt)
        self.event(button, "PRESS", x0, y0, shift=shift, ctrl=ctrl, alt=alt)
        yield from self._pause(wait)
        yield from self.move(x1, y1, steps=steps, shift=shift, ctrl=ctrl, alt=alt, wait=wait)
        if hold is not None:
            yield from hold()
        self.event(button, "RELEASE", x1, y1, shift=shift, ctrl=ctrl, alt=alt)
        self._modifiers("RELEASE", shift, ctrl, alt)
        yield 0.0

    def press(self, key: str, shift: bool = False, ctrl: bool = False, alt: bool = False,
              at: tuple[int, int] | None = None, unicode: str | None = None,
              wait: float | None = None) -> Step:
        """Press and release ``key`` (an event type: 'ESC', 'NUMPAD_0', 'Z', ...)
        with modifiers, after moving the mouse to ``at`` (keys go to the area
        under the mouse)."""
        if at is not None:
            yield from self.move(*at, wait=wait)
        self._modifiers("PRESS", shift, ctrl, alt)
        self.event(key, "PRESS", shift=shift, ctrl=ctrl, alt=alt, unicode=unicode)
        yield from self._pause(wait)
        self.event(key, "RELEASE", shift=shift, ctrl=ctrl, alt=alt)
        self._modifiers("RELEASE", shift, ctrl, alt)
        yield 0.0

    def type_text(self, text: str, wait: float | None = None) -> Step:
        """Type ``text`` into whatever has the keyboard (a text field being
        edited, a modal operator's numeric input): each character a key press
        carrying its unicode, Shift held for capitals."""
        for char in text:
            key, shift = _key_for(char)
            uni = char if char.isprintable() else None
            self._modifiers("PRESS", shift, False, False)
            self.event(key, "PRESS", shift=shift, unicode=uni)
            self.event(key, "RELEASE", shift=shift)
            self._modifiers("RELEASE", shift, False, False)
            yield from self._pause(wait)
        yield 0.0

    def close_splash(self, settle: float = 0.5) -> Step:
        """Close the splash screen (Esc with the mouse in the middle of the
        window) and let the screen redraw."""
        yield until(lambda: self.window.width > 0 and self.area("VIEW_3D").width > 0,
                    what="window ready")
        yield 0.3
        yield from self.press("ESC", at=(self.window.width // 2, self.window.height // 2))
        yield settle

    # -- buttons -------------------------------------------------------------
    def hovered_command(self, area: bpy.types.Area, region: bpy.types.Region) -> str:
        """The Python command of the button under the mouse in ``region``
        ('' if none): what Blender's "Copy Python Command" would copy."""
        wm = bpy.context.window_manager
        wm.clipboard = ""
        try:
            with self.override(area, region):
                bpy.ops.ui.copy_python_command_button()
        except RuntimeError:  # poll failed: no button (or not an operator button) here
            return ""
        return wm.clipboard

    def find_button(self, area: bpy.types.Area, region: bpy.types.Region, command: str,
                    step: int = 6, columns: tuple[float, ...] = (0.5, 0.25, 0.75, 0.12, 0.88),
                    scroll: int = 12) -> Step:
        """Find the operator button whose Python command contains ``command``
        (e.g. ``"bpy.ops.trapeze.solve("``) by hovering over ``region``
        (scanning down each column); ``pos = yield from ui.find_button(...)``
        gives the window coordinates of the middle of the button. When it is
        not in view, the region is scrolled down with the mouse wheel (up to
        ``scroll`` times, 3 notches each) and scanned again.

        Python cannot ask where Blender laid out a button, but the button under
        the mouse is the region's active one, whose command
        ``ui.copy_python_command_button`` copies. A probe is one event-loop
        pass that redraws only the region: a few ms. The region takes the
        move one pass late (read at once, the active button lags a few
        pixels behind the mouse), so each probe waits two passes."""
        def probe(x: int, y: int) -> Step:
            yield from self.move(x, y)
            yield 0.0
            return command in self.hovered_command(area, region)

        def wheel(event_type: str) -> Step:  # 3 notches; True when the view moved
            before = tuple(region.view2d.region_to_view(0, 0))
            yield from self.move(*self.center(region))
            for _ in range(3):
                self.event(event_type, "PRESS")
            yield 0.0
            yield 0.0
            return tuple(region.view2d.region_to_view(0, 0)) != before

        # The middle column first, scrolling down; then the other columns.
        first = tuple(c for c in columns if c == columns[0])
        for cols in (first, tuple(c for c in columns if c not in first)):
            if not cols:
                continue
            for attempt in range(scroll + 1):
                for fraction in cols:
                    x = region.x + round(region.width * fraction)
                    for y in range(region.y + region.height - step // 2, region.y, -step):
                        hit = yield from probe(x, y)
                        if not hit:
                            continue
                        # Refine: the extent of the button along this column and row.
                        top, bottom = y, y
                        while top + 1 < region.y + region.height and (yield from probe(x, top + 1)):
                            top += 1
                        while bottom - 1 > region.y and (yield from probe(x, bottom - 1)):
                            bottom -= 1
                        yc = (top + bottom) // 2
                        left, right = x, x
                        while left - 2 > region.x and (yield from probe(left - 2, yc)):
                            left -= 2
                        while right + 2 < region.x + region.width and (yield from probe(right + 2, yc)):
                            right += 2
                        pos = ((left + right) // 2, yc)
                        self.log(f"button {command!r} at window {pos} ({right - left + 1}x{top - bottom + 1} px)")
                        return pos
                if attempt == scroll or not (yield from wheel("WHEELDOWNMOUSE")):
                    break
            for _ in range(4 * scroll):  # back to the top
                if not (yield from wheel("WHEELUPMOUSE")):
                    break
        raise ScenarioFailure(f"no button {command!r} in the {area.type} area's {region.type} region")

    def scroll(self, region: bpy.types.Region, notches: int) -> Step:
        """Turn the mouse wheel over ``region``: ``notches`` > 0 scrolls down."""
        yield from self.move(*self.center(region))
        for _ in range(abs(notches)):
            self.event("WHEELDOWNMOUSE" if notches > 0 else "WHEELUPMOUSE", "PRESS")
        yield 0.0

    def click_button(self, area: bpy.types.Area, region: bpy.types.Region, command: str, **find: Any) -> Step:
        """Find the button (:meth:`find_button`) and click it, one event a
        pass (a press queued with the move that activates the button can be
        lost)."""
        pos = yield from self.find_button(area, region, command, **find)
        yield from self.click(*pos, wait=0.05)
        return pos

    def sidebar(self, area: bpy.types.Area, tab: str | None = None) -> Step:
        """Open the area's sidebar (N, with the mouse over the area) if closed,
        switch it to ``tab``; ``region = yield from ui.sidebar(area, "Trapeze")``."""
        space = area.spaces.active
        if not space.show_region_ui:
            yield from self.press("N", at=self.center(self.region(area)))
            yield until(lambda: space.show_region_ui, what="the sidebar open")
        region = self.region(area, "UI")
        if tab is not None and region.active_panel_category != tab:
            region.active_panel_category = tab
            region.tag_redraw()
            yield 0.1
            check(region.active_panel_category == tab, f"no sidebar tab {tab!r}")
        return region

    # -- extension -----------------------------------------------------------
    def install_extension(self, zip_path: str, module: str = "bl_ext.user_default.trapeze") -> None:
        """Install and enable an extension zip the way Blender's
        Install-from-Disk does; fail unless ``module`` is then enabled."""
        with self.override():
            result = bpy.ops.extensions.package_install_files(
                filepath=zip_path, repo="user_default", enable_on_install=True)
        check(result == {"FINISHED"}, f"package_install_files returned {result}")
        check(module in bpy.context.preferences.addons, f"{module} is not enabled after install")

    # -- screenshots ---------------------------------------------------------
    def screenshot(self, name: str) -> str:
        """Capture the whole X screen into ``out_dir/name`` (PNG).

        ``bpy.ops.screen.screenshot`` gives a black image under Xvfb, so this
        uses ImageMagick's ``import -window root``. Yield a moment before it
        (``yield 0.3``) after changing anything, so that Blender has redrawn."""
        path = os.path.join(self.out_dir, name)
        proc = subprocess.run(["import", "-window", "root", path],
                              capture_output=True, text=True, timeout=60)
        check(proc.returncode == 0 and os.path.exists(path),
              f"import -window root {path} failed: {proc.stderr.strip()}")
        self.screenshots.append(path)
        self.log(f"screenshot: {path}")
        return path


# -- the runner --------------------------------------------------------------

def _flush_all() -> None:
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:
            pass
    try:  # Blender's own printf output, which os._exit would lose
        ctypes.CDLL(None).fflush(None)
    except Exception:
        pass


def hard_exit(code: int) -> None:
    """Exit the process now with ``code``, output flushed."""
    _flush_all()
    os._exit(code)


def run(scenario: Callable[[UI], Iterator[Any]], out_dir: str | None = None,
        timeout: float | None = None, first_delay: float = 0.2,
        clean_quit: bool = True) -> UI:
    """Run ``scenario(ui)`` step by step from ``bpy.app.timers``; exit Blender
    with 0 when it finished with no error, else 1 (124 on time-out)."""
    args = parse_args(known_only=True) if out_dir is None or timeout is None else None
    out_dir = out_dir or args.out
    timeout = timeout or args.timeout
    check(bpy.app.background is False, "harness.run needs the UI (not --background)")
    ui = UI(out_dir)
    started = time.monotonic()

    original_hook = sys.excepthook

    def excepthook(etype, value, tb):
        ui.errors.append("".join(traceback.format_exception(etype, value, tb)).rstrip())
        original_hook(etype, value, tb)

    sys.excepthook = excepthook

    def watchdog() -> None:
        print(f"{RESULT_PREFIX} FAIL: timed out after {timeout:.0f} s", flush=True)
        hard_exit(124)

    dog = threading.Timer(timeout, watchdog)
    dog.daemon = True
    dog.start()

    gen = scenario(ui)
    state: dict[str, Any] = {"until": None}

    def finish(failure: str | None) -> None:
        dog.cancel()
        if failure is None and ui.errors:
            failure = f"{len(ui.errors)} Python error(s) were printed:\n" + "\n".join(ui.errors)
        took = time.monotonic() - started
        if failure is None:
            print(f"{RESULT_PREFIX} PASS ({took:.1f} s, {ui.steps} steps, {len(ui.screenshots)} screenshot(s))",
                  flush=True)
            if clean_quit:
                # Disable the add-ons first, so that an error in Trapeze's unregister() still shows in the log
                # (which the host scans), then leave without Blender's own teardown: Debian's 4.3 under Xvfb's
                # software GL crashed there (exit 139, after a PASS) in 1 of 6 runs of the same scenario.
                import addon_utils

                for mod in [m for m in bpy.context.preferences.addons.keys() if "trapeze" in m]:
                    addon_utils.disable(mod, default_set=True, handle_error=lambda err: print(
                        f"Error: disabling {mod}: {err!r}", flush=True))
            hard_exit(0)
        print(f"{RESULT_PREFIX} FAIL: {failure}", flush=True)
        try:  # what the screen showed when it failed
            name = os.path.splitext(os.path.basename(sys.argv[sys.argv.index("--python") + 1]))[0]
            ui.screenshot(f"FAILED-{name}.png")
        except Exception as err:
            print(f"no failure screenshot: {err}", flush=True)
        hard_exit(1)

    def tick() -> float | None:
        try:
            pending: Until | None = state["until"]
            if pending is not None:
                now = time.monotonic()
                if pending.condition():
                    state["until"] = None
                    ui.log(f"{pending.what}: after {pending.timeout - (pending.deadline - now):.2f} s")
                elif now > pending.deadline:
                    raise ScenarioFailure(f"timed out after {pending.timeout} s waiting for {pending.what}")
                else:
                    return pending.interval
            ui.steps += 1
            try:
                value = next(gen)
            except StopIteration:
                finish(None)
                return None
            if isinstance(value, Until):
                value.deadline = time.monotonic() + value.timeout
                state["until"] = value
                return 0.0
            return float(value or 0.0)
        except Exception:
            finish("exception in a step:\n" + traceback.format_exc().rstrip())
            return None

    bpy.app.timers.register(tick, first_interval=first_delay)
    return ui
