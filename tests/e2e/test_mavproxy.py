"""MAVProxy (1.8.75, console only, no GUI modules), written by others, driven through its
stdin against the real processes in lockstep: a mode change (`long DO_SET_MODE`, since
MAVProxy's own `mode NAME` does not know PX4's names), `arm throttle`, `takeoff 2`, and
`param set` of a gain read back through the protocol.

MAVProxy talks on the API link; our recording ground station on the GCS link checks each
effect on the vehicle (HEARTBEAT, LOCAL_POSITION_NED, PARAM_VALUE). First of all, soon after
MAVProxy's "Detected vehicle", `param set MIS_TAKEOFF_ALT 3.5` works (issue 20: MAVProxy
downloads `@PARAM/param.pck` over MAVLink FTP).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

from quadsil import px4modes
from tests.conftest import free_udp_port
from tests.support.procs import Proc, mavutil, wait_for
from tests.support.protocol import ARMED_FLAG, IN_AIR, Station, vehicle

pytestmark = pytest.mark.e2e

MAVPROXY = Path(sys.executable).parent / "mavproxy.py"
MODE = {name: m.custom_mode for name, m in px4modes.MODES.items()}


class MavProxy(Proc):
    """mavproxy.py as a child process: commands on stdin, output collected by a thread."""

    def __init__(self, port: int, cwd: Path) -> None:
        super().__init__(
            [str(MAVPROXY), "--master", f"udpin:127.0.0.1:{port}"],
            "mavproxy",
            module=False,
            cwd=cwd,  # mav.tlog and mav.parm land here, not in the repository
            env={"HOME": str(cwd)},
            stdin=True,
        )

    def send(self, line: str) -> None:
        assert self.p.stdin is not None and self.p.poll() is None, self.output
        self.p.stdin.write(line + "\n")
        self.p.stdin.flush()

    def wait_output(self, fragment: str, timeout: float = 10.0) -> None:
        wait_for(lambda: fragment in self.output, timeout, f"MAVProxy printing {fragment!r}")

    def stop(self) -> None:
        if self.p.poll() is None:
            try:
                self.send("exit")
                self.p.wait(5)
            except (subprocess.TimeoutExpired, OSError, AssertionError):
                self.p.kill()
                self.p.wait(5)
        self._t.join(2)


@pytest.mark.skipif(
    not MAVPROXY.exists() or shutil.which("true") is None, reason="MAVProxy not installed"
)
def test_mavproxy_mode_arm_takeoff_param_set(tmp_path) -> None:
    api_port = free_udp_port()
    with vehicle(tmp_path, api_port=api_port) as v:
        st: Station = v.st
        # Pre-arm checks pass once the estimator has converged.
        st.wait("SYS_STATUS", lambda m: m.onboard_control_sensors_health & 0x10000000, 40)
        mp = MavProxy(api_port, tmp_path)
        try:
            mp.wait_output("Detected vehicle", 30)
            detected = time.monotonic()
            mp.wait_output("online system 1", 30)
            try:
                _param_set_at_once(mp, st, detected)
                _drive(mp, st)
            except (AssertionError, TimeoutError) as e:
                raise AssertionError(f"{e}\n--- MAVProxy ---\n{mp.output[-3000:]}") from e
        finally:
            mp.stop()
        assert v.ap.alive(), v.output()
    # MAVProxy's log is complete once it has exited
    assert _set_before_list(tmp_path / "mav.tlog"), "no param.pck download before PARAM_SET"


def _param_set_at_once(mp: MavProxy, st: Station, detected: float) -> None:
    """Issue 20: MAVProxy's `param` module asks for `@PARAM/param.pck?withdefaults=1` over
    MAVLink FTP on its first 1 s tick; the autopilot serves it (ArduPilot's packed file), so
    MAVProxy knows every parameter one download later and `param set MIS_TAKEOFF_ALT 3.5`
    works ~1 s after "Detected vehicle" (a NAK, as PX4 answers, made it wait a 2nd tick for
    PARAM_REQUEST_LIST and the stream: 1.7-3 s). Checked by what cannot depend on the load:
    MAVProxy says it received them over FTP, and its log (read once it has exited) holds the
    download before its PARAM_SET and no PARAM_REQUEST_LIST before it; the time taken is
    printed, bounded generously (a loaded machine slows MAVProxy itself)."""
    done = None
    while time.monotonic() - detected < 60.0:
        mp.send("param set MIS_TAKEOFF_ALT 3.5")
        time.sleep(0.1)
        if st.param_read("MIS_TAKEOFF_ALT").param_value == pytest.approx(3.5):
            done = time.monotonic() - detected
            break
    assert done is not None, "param set MIS_TAKEOFF_ALT did not work within 60 s"
    print(f"MAVProxy: param set worked {done:.2f} s after 'Detected vehicle'")
    assert re.search(r"Received \d+ parameters \(ftp\)", mp.output), mp.output[-2000:]
    assert done < 10.0, f"param set took {done:.1f} s"
    mp.send("param set MIS_TAKEOFF_ALT 2.5")  # back to the default the flight below expects
    wait_for(
        lambda: st.param_read("MIS_TAKEOFF_ALT").param_value == pytest.approx(2.5),
        10,
        "MIS_TAKEOFF_ALT = 2.5 again",
        poll=0.3,
    )


def _set_before_list(tlog: Path) -> bool:
    """MAVProxy's telemetry log: its OpenFileRO of @PARAM/param.pck was ACKed (with the
    file's size), and its first PARAM_SET came before any PARAM_REQUEST_LIST of its own.
    Prints where the time went, on MAVProxy's clock, from the vehicle's first HEARTBEAT."""
    from quadsil import ftp_wire

    log = mavutil.mavlink_connection(str(tlog))
    asked: set[int] = set()
    at: dict[str, float] = {}
    kinds = ["HEARTBEAT", "FILE_TRANSFER_PROTOCOL", "PARAM_SET", "PARAM_REQUEST_LIST"]
    while (m := log.recv_match(type=kinds)) is not None:
        kind = m.get_type()
        if kind == "HEARTBEAT":
            if m.get_srcSystem() == 1:
                at.setdefault("heartbeat", m._timestamp)
            continue
        if kind == "PARAM_REQUEST_LIST":
            return False
        if kind == "PARAM_SET":
            t = {k: f"+{v - at.get('heartbeat', v):.2f}" for k, v in at.items()}
            print(f"MAVProxy's log (s from the first HEARTBEAT): {t}, PARAM_SET "
                  f"+{m._timestamp - at.get('heartbeat', m._timestamp):.2f}")  # fmt: skip
            return "ack" in at
        p = ftp_wire.Payload.parse(bytes(m.payload))
        if p.opcode == ftp_wire.OPEN_RO and p.path().startswith("@PARAM/param.pck"):
            asked.add((p.seq + 1) & 0xFFFF)
            at.setdefault("asked", m._timestamp)
        elif p.opcode == ftp_wire.ACK and p.req_opcode == ftp_wire.OPEN_RO and p.seq in asked:
            at.setdefault("ack", m._timestamp)
        elif p.req_opcode == ftp_wire.BURST and "ack" in at:
            at["last burst packet"] = m._timestamp
    return False


def _drive(mp: MavProxy, st: Station) -> None:
    c = st.cursor()
    mp.send("long DO_SET_MODE 1 3 0")  # POSCTL
    st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["POSCTL"], 5, c)
    mp.send("long DO_SET_MODE 1 4 3")  # AUTO.LOITER
    st.wait("HEARTBEAT", lambda m: m.custom_mode == MODE["AUTO.LOITER"], 5, c)
    mp.wait_output("DO_SET_MODE: ACCEPTED", 5)

    mp.send("arm throttle")
    st.wait("HEARTBEAT", lambda m: m.base_mode & ARMED_FLAG, 10, c)
    st.command(512, 242)  # REQUEST_MESSAGE HOME_POSITION
    home = st.latest("HOME_POSITION")

    # MAVProxy sends NAV_TAKEOFF with param7 = 2 (m AMSL to PX4): below home +
    # MIS_TAKEOFF_ALT (2.5 m), so PX4 (and we) take off to that minimum, and say so.
    c = st.cursor()
    mp.send("takeoff 2")
    st.wait_text("minimum takeoff altitude", c, 10)
    st.wait("EXTENDED_SYS_STATE", lambda m: m.landed_state == IN_AIR, 30, c)
    st.wait("LOCAL_POSITION_NED", lambda m: abs(m.z - (home.z - 2.5)) < 0.1, 30, c)

    # MAVProxy got its parameters over MAVLink FTP (param.pck).
    wait_for(lambda: re.search(r"Received \d+ parameters", mp.output), 30, "MAVProxy params")
    old = st.param_read("FT_K1_X").param_value
    assert old != pytest.approx(2.5)
    mp.send("param set FT_K1_X 2.5")
    wait_for(
        lambda: st.param_read("FT_K1_X").param_value == pytest.approx(2.5),
        10,
        "FT_K1_X = 2.5 read back",
        poll=0.3,
    )
    # ... and the vehicle still holds its altitude with the new gain, in flight.
    time.sleep(1.0)
    assert abs(st.latest("LOCAL_POSITION_NED").z - (home.z - 2.5)) < 0.15
