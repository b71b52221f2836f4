"""A two-process run: the emulated plant in one process (`hil emulate`), the supervisor
in another (`hil run --no-plant`), over python-can-remote served by `hil hub` on
127.0.0.1 (config/two-process.yaml), both in real time.

    .venv/bin/python tools/two_process.py [--duration S] [--config PATH] [--out DIR]

Prints what the link sustained: measurement frames the supervisor received per
second against the 6000/s the plant sends, the age of the measurements it used,
its deadline misses, and the plant's late ticks.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
HIL = [sys.executable, "-m", "hil.cli"]


def wait_for_ports(ports: list[int], timeout: float = 10.0) -> None:
    import socket

    end = time.monotonic() + timeout
    for port in ports:
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.2):
                    break
            except OSError:
                if time.monotonic() > end:
                    raise RuntimeError(f"hub did not open 127.0.0.1:{port}") from None
                time.sleep(0.05)


class LineReader:
    """Every line of a process's stream, read by a thread (so that the harness can wait for
    one line without blocking on, or losing, the others)."""

    def __init__(self, stream) -> None:
        self.lines: list[str] = []
        self._seen = threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream) -> None:
        for line in stream:
            with self._seen:
                self.lines.append(line)
                self._seen.notify_all()
        with self._seen:
            self.lines.append("")        # EOF
            self._seen.notify_all()

    def wait_for(self, prefix: str, timeout: float) -> None:
        with self._seen:
            ok = self._seen.wait_for(lambda: any(x.startswith(prefix) or x == "" for x in self.lines), timeout)
        if not ok or not any(x.startswith(prefix) for x in self.lines):
            raise RuntimeError(f"no line {prefix!r} within {timeout} s: {''.join(self.lines)[-2000:]}")

    def text(self) -> str:
        self._thread.join(timeout=10)
        return "".join(self.lines)


def two_process_run(duration: float, config: Path, out: Path, kill_plant_after: float | None = None,
                    startup_timeout: float = 120.0) -> dict:
    """Hub, plant and supervisor as three processes. The supervisor is started once the plant
    ticks, and the plant stopped (SIGINT) once the supervisor is done: builds and numba
    compiles, slow on a loaded machine, never eat into the run. With `kill_plant_after`, the
    plant is killed (SIGKILL) that many seconds after the supervisor's loop started."""
    out.mkdir(parents=True, exist_ok=True)
    hub = subprocess.Popen([*HIL, "hub", "--config", str(config)], cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True)
    try:
        try:
            wait_for_ports([54701, 54702])
        except RuntimeError:
            hub.terminate()
            raise RuntimeError(f"hub did not start: {hub.communicate(timeout=10)[0][-2000:]}") from None
        plant = subprocess.Popen([*HIL, "emulate", "--config", str(config), "--duration", str(duration + 600.0)],
                                 cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        plant_out, _plant_err = LineReader(plant.stdout), LineReader(plant.stderr)   # drained: a full pipe blocks
        sup = None
        try:
            plant_out.wait_for("emulating", startup_timeout)
            sup = subprocess.Popen([*HIL, "run", "--config", str(config), "--no-plant", "--clock", "realtime",
                                    "--duration", str(duration), "--rerun", "off", "--out", str(out)],
                                   cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
            sup_out, sup_err = LineReader(sup.stdout), LineReader(sup.stderr)
            sup_err.wait_for("started:", startup_timeout)
            if kill_plant_after is not None:
                time.sleep(kill_plant_after)
                plant.kill()
            sup.wait(timeout=duration + 120)
            sup_out.text()
        finally:
            if sup is not None and sup.poll() is None:  # a harness error or a hung supervisor: no orphan
                sup.kill()
                sup.wait(timeout=10)
            if plant.poll() is None:
                plant.send_signal(signal.SIGINT)       # hil emulate prints its report and exits
            plant.wait(timeout=60)
    finally:
        hub.terminate()
        hub.wait(timeout=10)
    sup_text, plant_text = sup_err.text(), plant_out.text()
    if sup.returncode != 0:
        raise RuntimeError(f"supervisor failed: {sup_text[-2000:]}")
    summary = json.loads((out / "summary.json").read_text())
    if kill_plant_after is not None:
        return {"summary": summary, "plant_returncode": plant.returncode}
    plant_report = json.loads(plant_text.strip().splitlines()[-1])
    received = summary["can"]["supervisor"]["received"]
    wall = summary["wall_s"]
    return {
        "duration_s": duration,
        "measurement_frames_per_s": round(received / wall, 1),
        "plant_frames_per_s": round(plant_report["frames"]["sent"] / plant_report["wall_s"], 1),
        "tension_error_max_n": summary["tension"]["measured_error_max_n"],
        "measurement_age_p50_ms": summary["timing"].get("measurement_age_p50_ms"),
        "measurement_age_p99_ms": summary["timing"].get("measurement_age_p99_ms"),
        "supervisor_deadline_misses": summary["timing"]["deadline_misses"],
        "supervisor_tick_p99_us": summary["timing"]["tick_p99_us"],
        "plant_late_ticks": plant_report["late_ticks"],
        "plant_ticks": plant_report["ticks"],
        "missing_measurement_ticks": summary.get("missing_measurement_ticks"),
        "torque_frames_received_by_plant": plant_report["frames"]["received"],
        "supervisor_mode": summary["supervisor_mode"],
    }


def config_at_rate(base: Path, rate_hz: float, out: Path, grace_ticks: int | None = None,
                   strategy: str | None = None) -> Path:
    """A variant of the config at another loop rate (file written next to the run), and
    optionally another sensor grace and collision strategy."""
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"config-{rate_hz:g}hz.yaml"
    text = f"extends: {base.resolve()}\ncontrol:\n  rate_hz: {rate_hz}\n"
    if grace_ticks is not None:
        text += f"can:\n  sensor_grace_ticks: {grace_ticks}\n"
    if strategy is not None:
        text += f"safety:\n  strategy: '{strategy}'\n"
    path.write_text(text)
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "two-process.yaml")
    ap.add_argument("--rates", type=float, nargs="+", default=[1000.0], help="loop rates to try (Hz)")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "two-process")
    args = ap.parse_args()
    for rate in args.rates:
        cfg = config_at_rate(args.config, rate, args.out) if rate != 1000.0 else args.config
        report = two_process_run(args.duration, cfg, args.out / f"{rate:g}hz")
        print(json.dumps({"rate_hz": rate, **report}))


if __name__ == "__main__":
    main()
