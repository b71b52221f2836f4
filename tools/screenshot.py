"""A screenshot of a run's recording in Rerun's web viewer, served on 127.0.0.1 and
loaded in headless Chromium (Debian's `chromium` and `chromium-driver`: apt-get install
chromium chromium-driver).

    .venv/bin/python tools/screenshot.py [--rrd PATH] [--out docs/figures/rerun-web.png] [--wait 60]
    .venv/bin/python tools/screenshot.py --live [--at 8] [--rt] [--out docs/figures/rerun-live.png]

Without --rrd, a short run is made first: a press on cable 8 from 5 s, the recording
ending while the collision is being managed (the cable drawn red, the hand's arrow on
it). With --live, the same press in a real-time `hil run --rerun serve` of 14 s: the browser opens the live
viewer as soon as the run serves, and the screenshot is taken `--at` seconds into the run's loop, while the
collision is managed; the run's own report (missed deadlines while the browser was connected) is printed after.
Chromium may resolve nothing but 127.0.0.1 (the web viewer's own analytics and
example list fail to load, by design), and Rerun's CLI analytics are switched off.
"""

from __future__ import annotations

import argparse
import os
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


def browser():
    """Headless Chromium through selenium (SystemExit naming the packages when absent)."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    exe, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not exe or not driver:
        raise SystemExit("needs Debian's chromium and chromium-driver: apt-get install chromium chromium-driver")
    opts = webdriver.ChromeOptions()
    for a in CHROMIUM_ARGS:
        opts.add_argument(a)
    opts.binary_location = exe
    return webdriver.Chrome(service=Service(driver), options=opts)


def screenshot(url: str, out: Path, wait_s: float) -> None:
    d = browser()
    try:
        d.get(url)
        time.sleep(wait_s)          # the wasm viewer loads and renders with a software rasterizer
        out.parent.mkdir(parents=True, exist_ok=True)
        d.save_screenshot(str(out))
    finally:
        d.quit()


LIVE_SCENARIO = """- name: live-c8
  seed: 1
  duration: 14.0
  collisions:
    - {cable: 8, start: 5.0, position: 0.5, depth: 0.12, ramp: 0.5, hold: 4.0, release: 0.5}
"""


def live_screenshot(out: Path, at_s: float, rt: bool, run_dir: Path) -> str:
    """A real-time serve run of LIVE_SCENARIO with the browser on its live viewer, shot at_s into the loop; the
    run's printout."""
    import subprocess
    import sys

    scenario = run_dir.parent / "live-c8.yaml"
    scenario.write_text(LIVE_SCENARIO)
    cmd = [sys.executable, "-m", "hil.cli", "run", "--scenario", str(scenario), "--clock", "realtime", "--rerun",
           "serve", "--out", str(run_dir), "--force", *(["--rt"] if rt else [])]
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}          # its lines as they are printed, not at its end
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env)
    lines, d = [], None
    try:
        for line in proc.stdout:
            lines.append(line)
            if "web viewer at " in line and d is None:
                d = browser()
                d.get(line.split("web viewer at ", 1)[1].strip())
            if line.startswith("started:"):
                break
        started = time.monotonic()
        time.sleep(max(0.0, at_s - (time.monotonic() - started)))
        if d is not None:
            out.parent.mkdir(parents=True, exist_ok=True)
            d.save_screenshot(str(out))
        lines.extend(proc.stdout)
        proc.wait(timeout=120)
    finally:
        if d is not None:
            d.quit()
        if proc.poll() is None:
            proc.terminate()
    return "".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--rrd", type=Path)
    docs = Path(__file__).resolve().parent.parent / "docs"
    ap.add_argument("--out", type=Path, default=docs / "figures" / "rerun-web.png")
    ap.add_argument("--wait", type=float, default=60.0)
    ap.add_argument("--live", action="store_true", help="a live real-time serve run, shot during its collision")
    ap.add_argument("--at", type=float, default=8.0, help="with --live: s into the run's loop")
    ap.add_argument("--rt", action="store_true", help="with --live: the run with --rt")
    args = ap.parse_args()
    if args.live:
        out = args.out if args.out != docs / "figures" / "rerun-web.png" else docs / "figures" / "rerun-live.png"
        with tempfile.TemporaryDirectory() as tmp:
            report = live_screenshot(out, args.at, args.rt, Path(tmp) / "run")
        print(report)
        print(f"wrote {out} ({args.at:g} s into a live run)")
        return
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
