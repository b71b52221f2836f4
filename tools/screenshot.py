"""A screenshot of a run's recording in Rerun's web viewer, served on 127.0.0.1 and
loaded in headless Chromium (Debian's `chromium` and `chromium-driver`: apt-get install
chromium chromium-driver).

    .venv/bin/python tools/screenshot.py [--rrd PATH] [--out docs/figures/rerun-web.png] [--wait 60]

Without --rrd, a short run is made first: a press on cable 8 from 5 s, the recording
ending while the collision is being managed (the cable drawn red, the hand's arrow on
it). Chromium may resolve nothing but 127.0.0.1 (the web viewer's own analytics and
example list fail to load, by design), and Rerun's CLI analytics are switched off.
"""

from __future__ import annotations

import argparse
import shutil
import tempfile
import time
from pathlib import Path

from hil.config import load_config
from hil.run import run
from hil.scenario import Collision, Scenario
from hil.telemetry.server import start_server, stop_server

GRPC_PORT, WEB_PORT = 9887, 9097
CHROMIUM_ARGS = ("--headless=new", "--no-sandbox", "--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                 "--host-resolver-rules=MAP * ~NOTFOUND , EXCLUDE 127.0.0.1", "--window-size=1600,1000")


def demo_recording(out_dir: Path) -> Path:
    col = Collision(cable=8, start=5.0, position=0.5, depth=0.12, ramp=0.5, hold=4.0, release=0.5)
    run(load_config(), Scenario(name="screenshot-c8", seed=1, duration=8.0, collisions=[col]), out_dir,
        rerun_mode="save")
    return out_dir / "recording.rrd"


def screenshot(url: str, out: Path, wait_s: float) -> None:
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    browser, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not browser or not driver:
        raise SystemExit("needs Debian's chromium and chromium-driver: apt-get install chromium chromium-driver")
    opts = webdriver.ChromeOptions()
    for a in CHROMIUM_ARGS:
        opts.add_argument(a)
    opts.binary_location = browser
    d = webdriver.Chrome(service=Service(driver), options=opts)
    try:
        d.get(url)
        time.sleep(wait_s)          # the wasm viewer loads and renders with a software rasterizer
        out.parent.mkdir(parents=True, exist_ok=True)
        d.save_screenshot(str(out))
    finally:
        d.quit()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rrd", type=Path)
    docs = Path(__file__).resolve().parent.parent / "docs"
    ap.add_argument("--out", type=Path, default=docs / "figures" / "rerun-web.png")
    ap.add_argument("--wait", type=float, default=60.0)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rrd = args.rrd or demo_recording(Path(tmp))
        server = start_server(GRPC_PORT, WEB_PORT, str(rrd))
        try:
            url = f"http://127.0.0.1:{WEB_PORT}/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A{GRPC_PORT}%2Fproxy"
            screenshot(url, args.out, args.wait)
        finally:
            stop_server(server)
    print(f"wrote {args.out} (from {args.rrd or 'a fresh 8 s run'})")


if __name__ == "__main__":
    main()
