"""Nothing lost (issue 8): recordings survive a kill -9 of the recorder, the plant, the
autopilot.

One lockstep flight (hover at 2 m). `gs record A` is killed with SIGKILL while the vehicle
flies; `gs record B` then records while the plant (which writes its own CSV log) and, a
second later, the autopilot are killed with SIGKILL, and is itself killed last. Every file is
then read back: the tlog frame by frame to its end (at most the last frame torn), the JSON
lines line by line (at most the last line torn), the plant's CSV row by row; each holds its
data up to within its flush interval of the kill; `read_jsonl` and `gs plot` accept the files
and copies of them torn in the middle of their last record.
"""

from __future__ import annotations

import csv
import json
import math
import signal
import struct
import time
from pathlib import Path

import pytest

from groundstation import plot, record
from simplant.hil import LOG_COLUMNS, LOG_FLUSH_S
from tests.conftest import free_tcp_port, free_udp_port
from tests.support.params import write_params
from tests.support.procs import Proc, mavutil, running, wait_for
from tests.support.protocol import Station, takeoff

pytestmark = pytest.mark.e2e
LOW = {"flight": {"takeoff_alt_m": 1.0}}
SLACK_S = 1.0  # scheduling lag of a loaded 2-core machine (other suites running), wall s


def kill9(p: Proc) -> float:
    """SIGKILL, wait for the death; the wall time (time.time()) of the kill."""
    t = time.time()
    p.p.send_signal(signal.SIGKILL)
    p.p.wait(5)
    return t


# --- reading the files back -------------------------------------------------------------
def tlog_records(data: bytes) -> tuple[list[tuple[float, bytes]], int]:
    """Walk a tlog as [8-byte big-endian us stamp][MAVLink 2 frame]...: the (stamp s, frame)
    of every whole record, and how many bytes are left over at the end (a torn record)."""
    out, i = [], 0
    while i + 8 + 10 <= len(data):
        if data[i + 8] != 0xFD:
            raise AssertionError(f"offset {i + 8}: not a MAVLink 2 frame start")
        size = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
        if i + 8 + size > len(data):
            break
        out.append((struct.unpack(">Q", data[i : i + 8])[0] / 1e6, data[i + 8 : i + 8 + size]))
        i += 8 + size
    return out, len(data) - i


def check_tlog(path: Path) -> tuple[list[tuple[float, bytes]], int]:
    """Every whole record is a valid frame that pymavlink reads back, in order, to EOF."""
    records, torn = tlog_records(path.read_bytes())
    assert records, path
    assert torn < 8 + 280, torn  # less than one record (the largest MAVLink 2 record)
    log = mavutil.mavlink_connection(str(path), dialect="common")
    n = 0
    while (m := log.recv_match()) is not None:
        assert m.get_type() != "BAD_DATA", (n, m)
        assert m.get_msgbuf() == records[n][1]
        n += 1
    log.close()
    assert n == len(records), (n, len(records))
    return records, torn


def check_jsonl(path: Path) -> list[dict]:
    """Every line but possibly the last is a whole JSON record; read_jsonl keeps them all."""
    lines = path.read_text().split("\n")
    docs, torn = [], 0
    for i, line in enumerate(lines):
        if not line:
            assert i == len(lines) - 1, f"empty line {i}"
            continue
        try:
            docs.append(json.loads(line))
        except ValueError:
            assert i == len(lines) - 1, f"line {i} of {len(lines)} torn: {line[:80]!r}"
            torn += 1
    assert torn <= 1
    assert len(record.read_jsonl(path)) == len(docs)
    return docs


def check_plant_csv(path: Path) -> list[list[str]]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(LOG_COLUMNS), rows[0]
    body = rows[1:]
    whole = [r for r in body if len(r) == len(rows[0])]
    assert len(body) - len(whole) <= 1 and all(len(r) == len(rows[0]) for r in body[:-1])
    ts = [float(r[0]) for r in whole]
    assert ts == sorted(ts) and len(ts) > 100
    return whole


def torn_copy(whole: bytes, dst: Path, cut: int) -> Path:
    """Whole records without the last `cut` bytes: the last record torn in the middle."""
    dst.write_bytes(whole[:-cut])
    return dst


def check_plot(prefix: Path, out_dir: Path) -> dict:
    res = plot.plot_log(prefix, out_dir)
    assert res.figures and res.metrics_path.exists()
    return res.metrics


def test_recordings_survive_kill9_of_recorder_plant_and_autopilot(tmp_path) -> None:
    pp, gp, bind, zp = free_udp_port(), free_udp_port(), free_udp_port(), free_tcp_port()
    plant_csv = tmp_path / "plant.csv"
    plant = Proc(["simplant", "--link", f"udpin:127.0.0.1:{pp}", "--scenario", "hover",
                  "--seed", "3", "--log", str(plant_csv)], "plant")  # fmt: skip
    ap = Proc(["autopilot", "--plant", f"udpout:127.0.0.1:{pp}", "--gcs", f"udpout:127.0.0.1:{gp}",
               "--gcs-bind", f"127.0.0.1:{bind}", "--api", "none",
               "--zenoh-listen", f"tcp/127.0.0.1:{zp}", "--timing-json", str(tmp_path / "t.json"),
               "--params", write_params(tmp_path, LOW)], "autopilot")  # fmt: skip
    st = Station(gp)

    def recorder(out: Path) -> Proc:
        link = f"udpout:127.0.0.1:{bind}"  # the Station holds the GCS port: a second gs
        zenoh = ["--zenoh-connect", f"tcp/127.0.0.1:{zp}"]
        return Proc(["groundstation", "--sysid", "1", "--link", link, *zenoh, "record", str(out)],
                    out.name)  # fmt: skip

    def recording(out: Path, min_samples: int) -> bool:
        """Both files on disk, with min_samples states and a second of MAVLink."""
        j, t = out.with_name(out.name + ".telemetry.jsonl"), out.with_name(out.name + ".tlog")
        if not (j.exists() and t.exists()) or t.stat().st_size < 2000:
            return False
        return j.read_text().count("quadsil/1/state") >= min_samples

    a, b = tmp_path / "a", tmp_path / "b"
    rec_a = rec_b = None
    try:
        with running(plant, ap):
            st.wait_heartbeat(30)
            takeoff(st, 2.0)
            # (a) the recorder itself, mid-flight
            rec_a = recorder(a)
            wait_for(lambda: recording(a, 100), 20, f"recording a\n{rec_a.output}")
            t_a = kill9(rec_a)
            # (b) the plant, then the autopilot, under a running recorder
            rec_b = recorder(b)
            wait_for(lambda: recording(b, 100), 20, f"recording b\n{rec_b.output}")
            t_plant = kill9(plant)
            time.sleep(1.0)
            t_ap = kill9(ap)
            time.sleep(2 * record.FLUSH_S)  # nothing arrives now: the flusher alone
            assert rec_b.alive(), rec_b.output  # the recorder outlives what it records
            t_b = kill9(rec_b)
    finally:
        st.close()
        for r in (rec_a, rec_b):
            if r is not None:
                r.stop()

    # (a): everything up to within FLUSH_S of the kill, and still a flight to plot
    recs, _ = check_tlog(a.with_name("a.tlog"))
    a_tlog_last = recs[-1][0]
    assert t_a - record.FLUSH_S - SLACK_S < a_tlog_last < t_a
    docs = check_jsonl(a.with_name("a.telemetry.jsonl"))
    a_jsonl_last = docs[-1]["wall_s"]
    assert t_a - record.FLUSH_S - SLACK_S < a_jsonl_last < t_a
    states = [d for d in docs if d["key"] == "quadsil/1/state"]
    z = [d["payload"]["truth"]["position_m"][2] for d in states]
    assert min(z) > 1.8 and max(z) < 2.2  # it was flying: hovering at 2 m
    check_plot(a, tmp_path / "fig_a")

    # (b): the vehicle's last words before each death are on disk
    recs, _ = check_tlog(b.with_name("b.tlog"))
    stamps = [t for t, _ in recs]
    assert stamps[-1] < t_ap + SLACK_S  # nothing from a dead autopilot
    assert stamps[-1] > t_ap - 1.0 - SLACK_S  # its 1 Hz heartbeat until it died
    assert t_b - stamps[-1] > record.FLUSH_S  # killed long after: the flusher wrote it
    docs = check_jsonl(b.with_name("b.telemetry.jsonl"))
    states = [d for d in docs if d["key"] == "quadsil/1/state"]
    assert t_plant - 0.2 - SLACK_S < states[-1]["wall_s"] < t_plant + SLACK_S  # 100 Hz until
    metrics = check_plot(b, tmp_path / "fig_b")
    assert metrics["position_source"] == "truth"

    lags = {
        "a.tlog": t_a - a_tlog_last,
        "a.jsonl": t_a - a_jsonl_last,
        "b.state after plant": t_plant - states[-1]["wall_s"],
        "b.tlog after ap": t_ap - stamps[-1],
    }
    print("kill9: wall s between the kill and the last record:", json.dumps(lags))

    # the plant's CSV log: flushed every LOG_FLUSH_S; what the kill took is that window
    rows = check_plant_csv(plant_csv)
    assert plant_csv.stat().st_mtime > t_plant - LOG_FLUSH_S - SLACK_S
    t_last = float(rows[-1][0])
    sim_states = [d["payload"]["t_s"] for d in states]
    # lockstep: the autopilot's last state is at most the plant's last step; the CSV lags
    # the step by at most LOG_FLUSH_S of wall time (lockstep runs a few times real time)
    assert 0 <= sim_states[-1] - t_last < 5 * LOG_FLUSH_S, (sim_states[-1], t_last)
    assert math.isfinite(float(rows[-1][LOG_COLUMNS.index("z_m")]))

    # the autopilot writes its timing JSON at exit only: a kill -9 leaves none (the zenoh
    # `timing` topic in the recording is the durable copy)
    assert not (tmp_path / "t.json").exists()
    assert any(d["key"] == "quadsil/1/timing" for d in docs)

    # a record torn in the middle: the readers skip it and keep everything before
    tlog_whole = b"".join(struct.pack(">Q", round(t * 1e6)) + f for t, f in recs)
    jsonl_whole = "".join(json.dumps(d) + "\n" for d in docs).encode()
    for cut in (3, 11):
        got, rest = check_tlog(torn_copy(tlog_whole, tmp_path / "torn.tlog", cut))
        assert len(got) == len(recs) - 1 and rest > 0
        j = torn_copy(jsonl_whole, tmp_path / "torn.telemetry.jsonl", cut)
        assert len(check_jsonl(j)) == len(docs) - 1
    check_plot(tmp_path / "torn", tmp_path / "fig_torn")
    (tmp_path / "bin.telemetry.jsonl").write_bytes(jsonl_whole + b'{"wall_s": \xff\xfe')
    assert len(record.read_jsonl(tmp_path / "bin.telemetry.jsonl")) == len(docs)
