"""The run's record: the ring in memory, its Parquet parts on disk, the summary computed from either."""

from __future__ import annotations

import errno
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from hil.evaluation import chunks
from hil.evaluation.chunks import ChunkWriter, RunRecord, RunRows
from hil.evaluation.records import CONTROL_KEYS, Recorder, shapes
from hil.evaluation.summary import Quantiles, RunStats, build_summary, collision_records, run_stats
from hil.runtime.loop import LoopResult
from hil.scenario import Collision, Scenario


def fill(rec: Recorder, k0: int, k1: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Rows k0..k1-1 written into the ring as the loop would (slot k % capacity), t = k ms; what was written."""
    written = {}
    for key, shape in shapes(8).items():
        values = rng.normal(size=(k1 - k0, *shape))
        if key == "t":
            values = np.arange(k0, k1) * 1e-3
        for j, k in enumerate(range(k0, k1)):
            rec.arrays[key][k % rec.capacity] = values[j]
        written[key] = values
    rec.count = k1
    return written


def test_the_ring_gives_back_the_rows_it_holds_in_order_and_refuses_the_others():
    rng = np.random.default_rng(1)
    rec = Recorder(100, 8)
    truth = fill(rec, 0, 70, rng)
    truth2 = fill(rec, 70, 230, rng)          # round the ring more than once
    full = {k: np.concatenate((truth[k], truth2[k])) for k in truth}
    assert rec.oldest == 130
    for k0, k1 in ((130, 230), (150, 199), (199, 201), (229, 230), (180, 180)):
        rows = rec.rows(k0, k1)
        for key in shapes(8):
            np.testing.assert_array_equal(rows[key], full[key][k0:k1])
    np.testing.assert_array_equal(rec["tau_m"], full["tau_m"][130:])
    assert rec.t_end == pytest.approx(0.229)
    for k0, k1 in ((129, 140), (200, 231)):
        with pytest.raises(ValueError, match="not in the ring"):
            rec.rows(k0, k1)


def test_a_row_with_nothing_controlled_clears_what_the_slot_held_before():
    """A ring slot is reused: a tick without control output must not show the control of capacity ticks ago."""
    from types import SimpleNamespace

    rec = Recorder(4, 8)
    rng = np.random.default_rng(2)
    fill(rec, 0, 4, rng)
    meas = SimpleNamespace(q=np.zeros(8), tau=np.zeros(8), encoder_age=np.zeros(8), tension_age=np.zeros(8))
    sig = SimpleNamespace(g=np.zeros(8), f_eq=0.0, state=SimpleNamespace(code=0), collided=0, phase="monitoring")
    act = SimpleNamespace(tau_max=np.zeros(8), gamma_c_scale=np.ones(8), q_offset=np.zeros(8))
    tick = SimpleNamespace(control=None, command=np.zeros(8), action=act, signals=sig, pose=None)
    rec.record(4, 0.004, 0.004, meas, tick, [0.0] * 4, 0.0, False)
    row = rec.rows(4, 5)
    for key in (*CONTROL_KEYS, "p_meas", "angles_meas", "pose_residual_mm"):      # no pose either
        assert np.isnan(row[key]).all(), key
    assert row["traj_t"][0] == rec.rows(3, 4)["traj_t"][0]       # the trajectory's clock stood still


def test_every_column_of_a_row_holds_what_its_tick_gave():
    """record and record_truth write each of the row's columns (one compiled call each) from the value it stands
    for, in a slot that is not the first (the slot's offset) and next to rows written before."""
    from types import SimpleNamespace as NS

    from hil.runtime.pose import rotation

    rng = np.random.default_rng(5)
    v = lambda n=8: rng.normal(size=n)                      # noqa: E731
    rec = Recorder(16, 8)
    fill(rec, 0, 3, rng)
    before = rec.rows(0, 3)
    meas = NS(q=v(), tau=v(), encoder_age=np.abs(v()), tension_age=np.abs(v()))
    out = NS(tau_d=v(), reference=NS(q=v()), gamma_c=v(), desired=NS(position=v(3), angles=v(3)), qp=NS(ok=False),
             traj_time=12.5)
    tick = NS(control=out, command=v(), pose=NS(position=v(3), angles=v(3), residual_mm=0.7),
              action=NS(tau_max=v(), gamma_c_scale=v(), q_offset=v()),
              signals=NS(g=v(), f_eq=0.25, state=NS(code=3), collided=5, phase="probing"))
    angles = np.array([0.1, -0.2, 0.3])             # roll, pitch, yaw: what the truth's angles give back
    rot = rotation(angles)
    state = NS(position=v(3), rot=rot)
    truth = NS(tension=v(), contact_force=4.5, contact_cable=6, contact_point=v(3), contact_dir=v(3),
               contact_forces=np.array([np.nan, np.nan, 1.5, np.nan, np.nan, 4.5, np.nan, np.nan]))   # two hands
    rec.record_truth(3, state, truth)
    rec.record(3, 0.003, 0.0031, meas, tick, [1e-5, 2e-5, 3e-5, 4e-5], 2e-6, True)
    expected = {"t": 0.003, "stamp": 0.0031, "late": 1.0, "traj_t": 12.5, "qp_ok": 0.0, "f_eq": 0.25,
                "safety_state": 3.0, "collided": 5.0, "stage_s": [1e-5, 2e-5, 3e-5, 4e-5], "jitter_s": 2e-6,
                "meas_age": max(meas.encoder_age.max(), meas.tension_age.max()), "encoder_age": meas.encoder_age.max(),
                "tension_age": meas.tension_age.max(), "pose_residual_mm": 0.7, "safety_phase": 4.0,
                "q": meas.q, "tau_m": meas.tau,
                "tau_d": out.tau_d, "q_d": out.reference.q, "gamma_c": out.gamma_c, "p_des": out.desired.position,
                "angles_des": out.desired.angles, "torque": tick.command, "p_meas": tick.pose.position,
                "angles_meas": tick.pose.angles, "tau_max": tick.action.tau_max,
                "gamma_scale": tick.action.gamma_c_scale, "q_offset": tick.action.q_offset, "g": tick.signals.g,
                "p_true": state.position, "angles_true": angles, "tension_true": truth.tension,
                "contact_force": 4.5, "contact_cable": 6.0, "contact_point": truth.contact_point,
                "contact_dir": truth.contact_dir, "contact_forces": truth.contact_forces}
    assert sorted(expected) == sorted(shapes(8))
    row = rec.rows(3, 4)
    for key, value in expected.items():
        if key == "angles_true":             # through a rotation matrix and back: rounding, not exact
            np.testing.assert_allclose(row[key][0], value, rtol=0, atol=1e-15, err_msg=key)
        else:
            np.testing.assert_array_equal(row[key][0], value, err_msg=key)   # (NaN where NaN)
    assert rec.count == 4 and rec.late_ticks == 1
    for key, value in rec.rows(0, 3).items():              # the rows before are untouched
        np.testing.assert_array_equal(value, before[key], err_msg=key)
    rec.record_truth(3, state, NS(tension=v(), contact_force=0.0, contact_cable=0, contact_point=None,
                                  contact_dir=None, contact_forces=np.full(8, np.nan)))   # no hand now
    assert np.isnan(rec.arrays["contact_point"][3]).all() and np.isnan(rec.arrays["contact_dir"][3]).all()
    assert rec.arrays["contact_force"][3] == 0.0 and rec.arrays["contact_cable"][3] == 0.0


def test_parts_on_disk_read_back_bit_for_bit_and_by_pandas(tmp_path):
    rng = np.random.default_rng(3)
    rec = Recorder(1000, 8)
    writer = ChunkWriter(rec, tmp_path / "record", 300, RunStats())
    writer.folder.mkdir()
    written = {k: [] for k in shapes(8)}
    for k0 in range(0, 2450, 50):                       # the ring goes round twice while the writer keeps up
        w = fill(rec, k0, k0 + 50, rng)
        for k in written:
            written[k].append(w[k])
        writer._take_ready(final=False)                 # what the writer's thread does every 50 ms
    writer.close()
    assert writer.error is None and writer.written == 2450 and writer.parts == 9 and writer.rows_lost == 0
    full = {k: np.concatenate(v) for k, v in written.items()}
    disk = RunRecord(tmp_path / "record")
    assert disk.count == 2450 and [p.rows for p in disk.part_files] == [300] * 8 + [50]
    for key in shapes(8):
        np.testing.assert_array_equal(disk[key], full[key])
    win = disk.window(0.6, 1.25, ("tension_true",))
    keep = (full["t"] >= 0.6) & (full["t"] <= 1.25)
    np.testing.assert_array_equal(win["tension_true"], full["tension_true"][keep])
    frame = pd.read_parquet(tmp_path / "record")
    assert len(frame) == 2450 and "tau_m_8" in frame.columns and "stage_s_4" in frame.columns
    np.testing.assert_array_equal(frame["tau_m_3"].to_numpy(), full["tau_m"][:, 2])


def test_writing_a_part_imports_no_pandas(tmp_path):
    """pandas imported inside the lock-step writer's thread held the GIL for 0.6-1.3 s: the loop stalled."""
    code = ("import sys, numpy as np; from pathlib import Path; from hil.evaluation.chunks import write_part; "
            "from hil.evaluation.records import shapes; "
            "rows = {k: np.full((5,) + s, np.nan) for k, s in shapes(8).items()}; "
            f"write_part(Path({str(chunks.part_path(tmp_path, 0))!r}), rows); print('pandas' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
    back = RunRecord(tmp_path)
    assert back.count == 5 and np.isnan(back["tau_m"]).all()


def second_part_fails(monkeypatch, code: int, why: str) -> None:
    """chunks.write_part raising OSError(code, why) for part-00001 only, as a disk that fills or fails would."""
    real = chunks.write_part

    def failing(path, rows):
        if path.name == "part-00001.parquet":
            raise OSError(code, why)
        real(path, rows)

    monkeypatch.setattr(chunks, "write_part", failing)


def test_a_part_that_cannot_be_written_is_said_and_the_stats_still_see_every_row(tmp_path, monkeypatch):
    rng = np.random.default_rng(4)
    rec = Recorder(1000, 8)
    stats = RunStats()
    writer = ChunkWriter(rec, tmp_path / "record", 200, stats)
    writer.folder.mkdir()
    second_part_fails(monkeypatch, errno.ENOSPC, "No space left on device")
    fill(rec, 0, 700, rng)
    writer.close()
    assert writer.error == f"{tmp_path / 'record' / 'part-00001.parquet'}: No space left on device"
    assert writer.written == 200 and writer.rows_lost == 500 and stats.rows == 700
    rows = RunRows(RunRecord(writer.folder), rec, writer.written)       # the rest from the ring
    np.testing.assert_array_equal(rows["t"], np.arange(700) * 1e-3)


def test_a_writer_overtaken_by_the_ring_says_so():
    rec = Recorder(100, 8)
    writer = ChunkWriter(rec, None, 50, RunStats())
    fill(rec, 0, 250, np.random.default_rng(5))
    writer._write_failed = True                        # (no folder: only the stats take chunks)
    writer._take_ready(final=True)
    assert writer.error == "the record writer fell 250 rows behind the loop"
    assert writer.taken == 250 and writer.stats.rows == 100


def test_quantiles_agree_with_numpy_to_their_resolution():
    rng = np.random.default_rng(6)
    values = np.concatenate((rng.lognormal(np.log(2e-4), 0.5, 50000), rng.uniform(1e-3, 5e-2, 500), [0.0, 3.0]))
    qs = Quantiles()
    for part in np.array_split(values, 7):
        qs.add(part)
    for q in (1, 50, 90, 99, 99.9):
        assert qs.percentile(q) == pytest.approx(np.percentile(values, q), rel=3e-4)
    assert qs.percentile(100) == 3.0 and Quantiles().percentile(50) is None


def summary_of(rec, stats=None) -> dict:
    from hil.evaluation.summary import RunFacts

    sc = Scenario(name="s", seed=1, duration=2.4, collisions=[
        Collision(cable=3, start=0.5, position=0.5, depth=0.1, ramp=0.2, hold=0.2, release=0.2)])
    events = [{"t": 0.61, "kind": "detected", "cable": 3}, {"t": 0.61, "kind": "identified", "cable": 3},
              {"t": 1.9, "kind": "end_detected", "cable": 3}]
    facts = RunFacts(1e-3, 0, 0, events, "running", {}, {})
    return build_summary(rec, LoopResult(rec.count, 1.0, 0), "lockstep", sc, facts, stats)


def pressed(rec: Recorder, rng) -> None:
    """A record with sane values: cable 3 touched from 0.5 s to 1.1 s."""
    fill(rec, 0, 2400, rng)
    t = np.arange(2400) * 1e-3
    on = (t + 1e-3 >= 0.5) & (t + 1e-3 < 1.1)
    a = rec.arrays
    a["contact_cable"][:2400] = np.where(on, 3, 0)
    a["contact_force"][:2400] = np.where(on, 8.0 * np.sin(np.pi * (t - 0.5) / 0.6).clip(0), 0.0)
    a["contact_forces"][:2400] = np.nan
    a["contact_forces"][:2400, 2] = np.where(on, a["contact_force"][:2400], np.nan)
    a["safety_state"][:2400] = np.where((t >= 0.61) & (t < 1.9), 2, 0)
    a["stage_s"][:2400] = np.abs(a["stage_s"][:2400]) * 1e-4


def test_the_summary_from_parts_is_the_summary_from_one_record(tmp_path):
    """One run's rows, once as one record in memory, once as 7 parts on disk plus the ring's tail, and once
    through the writer's stats: one summary."""
    rng = np.random.default_rng(7)
    whole = Recorder(2400, 8)
    pressed(whole, rng)
    rec = Recorder(1000, 8)
    stats = RunStats()
    writer = ChunkWriter(rec, tmp_path / "record", 350, stats)
    writer.folder.mkdir()
    for k0 in range(0, 2400, 350):
        k1 = min(2400, k0 + 350)
        rows = whole.rows(k0, k1)
        for key, v in rows.items():
            for j, k in enumerate(range(k0, k1)):
                rec.arrays[key][k % rec.capacity] = v[j]
        rec.count = k1
        writer._take_ready(final=False)
    rows = RunRows(RunRecord(writer.folder), rec, writer.written)       # 6 parts, 300 rows in the ring
    assert writer.parts == 6 and rec.count - writer.written == 300
    expected = summary_of(whole)
    first = expected["collisions"][0]
    assert first["peak_contact_force_n"] == pytest.approx(8.0, abs=0.01)
    # 8 sin(pi (t - 0.5) / 0.6) reaches 5 N at t = 0.5 + 0.6 asin(5 / 8) / pi = 0.6290 s: the row of 0.629 s,
    # which holds the truth at 0.630 s.
    assert first["t_contact_5n"] == pytest.approx(0.5 + 0.6 * np.arcsin(5 / 8) / np.pi + 1e-3, abs=1.1e-3)
    if first["t_detected"] is not None:
        assert first["detected_after_5n_s"] == pytest.approx(first["t_detected"] - first["t_contact_5n"], abs=1e-4)
    assert summary_of(rows) == expected
    writer.close()
    assert summary_of(rows, stats) == expected == summary_of(RunRows(RunRecord(writer.folder), rec, writer.written))
    assert run_stats(whole).rows == stats.rows == 2400


def test_collision_windows_match_the_whole_record():
    """collision_records reads windows; on a record of sane presses it gives what a whole-record scan gives."""
    rng = np.random.default_rng(8)
    rec = Recorder(2400, 8)
    pressed(rec, rng)
    sc = Scenario(name="s", seed=1, duration=2.4, collisions=[
        Collision(cable=3, start=0.5, position=0.5, depth=0.1, ramp=0.2, hold=0.2, release=0.2)])
    (c,), false = collision_records(rec, sc, [{"t": 0.61, "kind": "detected", "cable": 3}], 1e-3)
    t = np.arange(2400) * 1e-3 + 1e-3
    touching = rec["contact_cable"] == 3
    assert c["t_end_true"] == pytest.approx(t[touching].max()) and false == 0
    contact = (t >= 0.5) & (t <= c["t_end_true"] + 1.0)
    assert c["peak_tension_n"] == pytest.approx(np.nanmax(rec["tension_true"][contact, 2]), abs=0.005)
    assert c["tension_after_5s_n"] is None                        # the run ended before 5.61 s


def test_a_part_that_fails_mid_run_is_a_protective_stop_and_the_summary_is_whole(cfg, tmp_path, monkeypatch):
    """Parts of 1 s; the second cannot be written: the run goes on to its end in a protective stop that says why,
    every row is in the summary's figures, and the parts that were written read back."""
    from hil.run import run

    second_part_fails(monkeypatch, errno.EIO, "Input/output error")
    small = cfg.model_copy(update={"record": cfg.record.model_copy(update={"ring_s": 3.0, "chunk_s": 1.0})})
    out = run(small, Scenario(name="eio", seed=1, duration=5.0), tmp_path / "run", rerun_mode="off")
    s = out.summary
    part = tmp_path / "run" / "record" / "part-00001.parquet"
    (stop,) = [e for e in s["events"] if e["kind"] == "protective_stop"]
    assert stop["reason"] == (f"the run's record not written ({part}: Input/output error): "
                              "the run's record is incomplete")
    assert 2.0 <= stop["t"] <= 3.0, stop                  # the thread looks every 50 ms of wall time
    assert [e["what"] for e in s["events"] if e["kind"] == "record_failed"] == ["the run's record"]
    assert s["record"] == {"folder": "record", "parts": 1, "rows_written": 1000, "rows_lost": 4000,
                           "error": f"{part}: Input/output error"}
    assert s["ticks"] == 5000 and s["duration_s"] == 5.0 and s["tracking"]["position_max_mm"] is not None
    assert RunRecord(tmp_path / "run" / "record").count == 1000


def test_the_writer_process_writes_what_the_thread_writes(tmp_path):
    """Real-time runs write the record from a process of its own: the same parts, the same stats, its failure told."""
    from hil.evaluation.chunks import WriterProcess

    rng = np.random.default_rng(9)
    rec = Recorder(4000, 8, shared=True)          # (the process takes a second or two to start: the ring holds it all)
    try:
        writer = WriterProcess(rec, tmp_path / "record", 200, with_stats=True).start()
        whole = {k: [] for k in shapes(8)}
        for k0 in range(0, 1500, 100):
            w = fill(rec, k0, k0 + 100, rng)
            for k in whole:
                whole[k].append(w[k])
        writer.close()
        assert writer.error is None and writer.written == 1500 and writer.parts == 8 and writer.rows_lost == 0
        disk = RunRecord(tmp_path / "record")
        np.testing.assert_array_equal(disk["q"], np.concatenate(whole["q"]))
        assert writer.stats.rows == 1500 and writer.stats.quantiles["tick"].n == 1500
    finally:
        rec.release()
    with pytest.raises(ValueError, match="shared memory"):
        WriterProcess(Recorder(10, 8), tmp_path / "x", 5, with_stats=False)


def test_tracking_pairs_rows_only_across_one_period():
    """p_true of row k (the state after tick k) meets the desired pose of row k + 1; across a real-time run's
    skipped periods there is no row k + 1 of that time, so the pair is left out: a platform that tracks perfectly
    at 0.1 m/s has no error, not the 3 mm a 30 ms gap would make of it."""
    from hil.evaluation.summary import TRACK_KEYS

    t = np.concatenate((np.arange(0, 1000), np.arange(1030, 2000))) * 1e-3        # 30 periods skipped at 1 s
    x = lambda s: np.column_stack((0.1 * s, np.zeros_like(s), np.full_like(s, 1.0)))   # noqa: E731 - m
    part = {"t": t, "p_des": x(t), "p_true": x(t + 1e-3), "p_meas": x(t), "angles_des": np.zeros((t.size, 3)),
            "angles_true": np.zeros((t.size, 3)), "angles_meas": np.zeros((t.size, 3))}
    stats = RunStats()
    stats._tracking({k: part[k] for k in TRACK_KEYS})
    tr = stats.tracking()
    assert tr["position_max_mm"] < 1e-6 and tr["measured"]["estimate_error_max_mm"] < 1e-6
    whole = RunStats()                                  # the same rows without the gap: the same (zero) error
    t2 = np.arange(0, 2000) * 1e-3
    whole._tracking({"t": t2, "p_des": x(t2), "p_true": x(t2 + 1e-3), "p_meas": x(t2),
                     **{k: np.zeros((t2.size, 3)) for k in ("angles_des", "angles_true", "angles_meas")}})
    assert whole.tracking()["position_max_mm"] < 1e-6
