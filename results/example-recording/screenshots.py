"""Screenshots of recordings in the real Rerun web viewer, as a reviewer on a headless machine
sees them.

    python results/example-recording/screenshots.py OUT_DIR NAME=FILE[,FILE...] [...]
        [--wait 75] [--size 1600x1000]

For each NAME=FILES: ``rerun --serve-web`` serves the files, headless Chromium (Debian packages
``chromium`` and ``chromium-driver``; ``pip install selenium``) opens the web viewer with software
WebGL, waits `--wait` seconds (the viewer needs about a minute to load and play a recording under
software rendering), and saves ``OUT_DIR/NAME.png``. Several files under one name open together
in one viewer. ``NAME=FILE@X,Y`` clicks the viewer at pixel (X, Y) after loading and waits
another 10 s before the screenshot (e.g. to select the other recording in the left panel).
"""

from __future__ import annotations

import argparse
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


def shoot(name: str, files: list[Path], out: Path, wait: float, size: tuple[int, int],
          click: tuple[int, int] | None) -> Path:
    from selenium import webdriver
    from selenium.common.exceptions import TimeoutException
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
        driver = webdriver.Chrome(options=options)
        try:
            driver.get(web_url(port, web_port))
            time.sleep(wait)
            if click is not None:
                canvas = driver.find_element(By.TAG_NAME, "canvas")
                width = canvas.size["width"]
                height = canvas.size["height"]
                # offsets are from the canvas's centre in Selenium 4
                ActionChains(driver).move_to_element_with_offset(
                    canvas, click[0] - width // 2, click[1] - height // 2).click().perform()
                time.sleep(10)
            path = out / f"{name}.png"
            for attempt in range(5):  # a busy software renderer can miss chromedriver's 10 s
                try:
                    driver.save_screenshot(str(path))
                    return path
                except TimeoutException:
                    if attempt == 4:
                        raise
                    time.sleep(5)
            return path
        finally:
            driver.quit()
    finally:
        stop(server)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("shots", nargs="+", help="NAME=FILE[,FILE...][@X,Y]")
    ap.add_argument("--wait", type=float, default=75.0)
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
        path = shoot(name, files, args.out, args.wait, size, click)
        print(f"{path} ({time.time() - start:.0f} s)", flush=True)


if __name__ == "__main__":
    sys.exit(main())
