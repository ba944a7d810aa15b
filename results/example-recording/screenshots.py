"""Screenshots of recordings in the real Rerun web viewer, as a reviewer on a headless machine
sees them.

    python results/example-recording/screenshots.py OUT_DIR NAME=FILE[,FILE...] [...]
        [--wait auto] [--poll 15] [--max-wait 600] [--size 1600x1000]

For each NAME=FILES: ``rerun --serve-web`` serves the files, headless Chromium (Debian packages
``chromium`` and ``chromium-driver``; ``pip install selenium``) opens the web viewer with software
WebGL, waits until the recording has loaded, and saves ``OUT_DIR/NAME.png``. With ``--wait
auto`` (the default) the page is captured every `--poll` seconds, and it has loaded when two
captures in a row are the same (the viewer draws nothing new once every view has its data);
the script prints that load time, the time from opening the page to the first of the two, so a
view that still says "No data" is never saved by a wait too short. ``--wait S`` waits a fixed S
seconds instead. Several files under one name open together in one viewer. ``NAME=FILE@X,Y``
clicks the viewer at pixel (X, Y) after loading and waits until the page is still again before
the screenshot (e.g. to select the other recording in the left panel).
"""

from __future__ import annotations

import argparse
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

from mtirl.review import stop, viewer_command, web_url

CHROMIUM_FLAGS = ("--headless=new", "--no-sandbox", "--use-angle=swiftshader", "--use-gl=angle",
                  "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist", "--disable-dev-shm-usage")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(port: int, timeout: float = 30.0) -> None:
    end = time.time() + timeout
    while time.time() < end:
        with socket.socket() as s:
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.3)
    raise SystemExit(f"the viewer did not listen on port {port} within {timeout:.0f} s")


def capture(driver) -> bytes:
    """The page as PNG bytes; retried, since a busy software renderer can miss chromedriver's
    10-s deadline."""
    from selenium.common.exceptions import TimeoutException

    for attempt in range(8):
        try:
            return driver.get_screenshot_as_png()
        except TimeoutException:
            if attempt == 7:
                raise
            time.sleep(10)
    raise AssertionError("unreachable")


def pixels(png: bytes):
    import io

    import numpy as np
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def settle(driver, poll: float, max_wait: float, opened: float) -> tuple[bytes, float | None]:
    """Capture every `poll` s until two captures in a row are the same: (the last capture, the
    seconds from `opened` to the first of the two), or the capture at `max_wait` and None."""
    previous, since = None, None
    while True:
        time.sleep(poll)
        now = time.time()
        png = capture(driver)
        image = pixels(png)
        if previous is not None and previous.shape == image.shape and (previous == image).all():
            return png, since - opened
        previous, since = image, now
        if now - opened > max_wait:
            return png, None


def shoot(name: str, files: list[Path], out: Path, wait: float | None, size: tuple[int, int],
          click: tuple[int, int] | None, poll: float = 15.0,
          max_wait: float = 600.0) -> tuple[Path, float | None]:
    """Save ``out/NAME.png``; returns it and the measured load time (None with a fixed wait, or
    when the page never settled within `max_wait`)."""
    from selenium import webdriver
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    port, web_port = free_port(), free_port()
    server = subprocess.Popen(viewer_command(files, web=True, port=port, web_port=web_port),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)
    try:
        wait_for(web_port)
        options = webdriver.ChromeOptions()
        for flag in CHROMIUM_FLAGS:
            options.add_argument(flag)
        options.add_argument(f"--window-size={size[0]},{size[1]}")
        local = shutil.which("chromedriver")  # the system's, not one fetched from the network
        service = webdriver.ChromeService(executable_path=local) if local else None
        driver = webdriver.Chrome(options=options, service=service)
        try:
            opened = time.time()
            driver.get(web_url(port, web_port))
            loaded = None
            if wait is None:
                png, loaded = settle(driver, poll, max_wait, opened)
            else:
                time.sleep(wait)
                png = capture(driver)
            if click is not None:
                canvas = driver.find_element(By.TAG_NAME, "canvas")
                width = canvas.size["width"]
                height = canvas.size["height"]
                # offsets are from the canvas's centre in Selenium 4
                ActionChains(driver).move_to_element_with_offset(
                    canvas, click[0] - width // 2, click[1] - height // 2).click().perform()
                png = settle(driver, 10.0, 120.0, time.time())[0] if wait is None else None
                if png is None:
                    time.sleep(10)
                    png = capture(driver)
            path = out / f"{name}.png"
            path.write_bytes(png)
            return path, loaded
        finally:
            driver.quit()
    finally:
        stop(server)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("shots", nargs="+", help="NAME=FILE[,FILE...][@X,Y]")
    ap.add_argument("--wait", default="auto", help="'auto' (until the page is still) or seconds")
    ap.add_argument("--poll", type=float, default=15.0, help="seconds between captures (auto)")
    ap.add_argument("--max-wait", type=float, default=600.0, help="give up waiting after (auto)")
    ap.add_argument("--size", default="1600x1000")
    args = ap.parse_args()
    size = tuple(int(v) for v in args.size.split("x"))
    args.out.mkdir(parents=True, exist_ok=True)
    for shot in args.shots:
        name, _, rest = shot.partition("=")
        rest, _, at = rest.partition("@")
        files = [Path(f) for f in rest.split(",")]
        for f in files:
            if not f.is_file():
                raise SystemExit(f"no such recording: {f}")
        click = tuple(int(v) for v in at.split(",")) if at else None
        start = time.time()
        wait = None if args.wait == "auto" else float(args.wait)
        path, loaded = shoot(name, files, args.out, wait, size, click, args.poll, args.max_wait)
        took = (f"loaded in {loaded:.0f} s" if loaded is not None else
                "fixed wait" if wait is not None else f"not still after {args.max_wait:.0f} s")
        print(f"{path}: {took} ({time.time() - start:.0f} s in all)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
