"""Rerun recording of a run, sent in column batches from the recorded arrays, off
the 1 kHz path (after the run, or by a flusher). Entity paths name cables 1..8."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr

from .loop import Recorder


def _scalars(stream: rr.RecordingStream, path: str, t: np.ndarray, values: np.ndarray) -> None:
    ok = np.isfinite(values)
    if ok.any():
        rr.send_columns(path, indexes=[rr.TimeColumn("sim_time", duration=t[ok])],
                        columns=rr.Scalars.columns(scalars=values[ok]), recording=stream)


def open_stream(mode: str, out_dir: Path, name: str) -> tuple[rr.RecordingStream | None, Path | None]:
    if mode == "off":
        return None, None
    stream = rr.RecordingStream("cdpr-hil", recording_id=name)
    path = None
    if mode == "save":
        path = out_dir / "recording.rrd"
        stream.save(str(path))
    elif mode == "spawn":
        stream.spawn()
    elif mode == "serve":
        stream.serve_grpc()
    else:
        raise ValueError(f"unknown rerun mode {mode!r}")
    return stream, path


def send_run(stream: rr.RecordingStream, rec: Recorder, threshold: float, events: list[dict]) -> None:
    t = rec["t"]
    dtau = rec["tau_m"] - rec["tau_d"]
    for i in range(8):
        c = f"cable_{i + 1}"
        _scalars(stream, f"signals/dtau/{c}", t, dtau[:, i])
        _scalars(stream, f"signals/tension/measured/{c}", t, rec["tau_m"][:, i])
        _scalars(stream, f"signals/tension/desired/{c}", t, rec["tau_d"][:, i])
        _scalars(stream, f"signals/corrector/{c}", t, rec["gamma_c"][:, i])
        _scalars(stream, f"signals/motor_torque/{c}", t, rec["torque"][:, i])
    _scalars(stream, "signals/dtau/threshold", t, np.full_like(t, threshold))
    for i in range(8):
        _scalars(stream, f"signals/g/cable_{i + 1}", t, rec["g"][:, i])
        _scalars(stream, f"signals/tau_max/cable_{i + 1}", t, rec["tau_max"][:, i])
    _scalars(stream, "signals/f_eq", t, rec["f_eq"])
    _scalars(stream, "safety/state", t, rec["safety_state"])
    _scalars(stream, "timing/tick_us", t, rec["stage_s"][:, :3].sum(axis=1) * 1e6)
    err = np.linalg.norm(rec["p_true"] - rec["p_des"], axis=1) * 1e3
    _scalars(stream, "tracking/position_error_mm", t, err)
    _scalars(stream, "truth/contact_force", t, rec["contact_force"])
    for ev in events:
        stream.set_time("sim_time", duration=ev["t"])
        stream.log("events", rr.TextLog(f"{ev['kind']}: {ev.get('detail', '')}"))
    stream.flush()
