"""Two pseudo-terminals joined back to back, what `socat pty,raw pty,raw` gives: bytes written
to one slave come out of the other. Each chunk is forwarded in two writes, so frames split
across reads on both sides. With `baud`, each direction carries at most what a serial line
does at 8N1 (baud/10 bytes/s) -- a pty itself has no baud rate -- and counts what it carried,
so a sender that outruns the line backs up (and loses frames) as it would on a radio.
"""

from __future__ import annotations

import os
import select
import threading
import time
import tty

BITS_PER_BYTE = 10  # 8N1
BURST_S = 0.2  # the relay may catch up this much line time after a late wake-up


class PtyPair:
    def __init__(self, baud: int | None = None) -> None:
        self.a_master, a_slave = os.openpty()
        self.b_master, b_slave = os.openpty()
        for fd in (a_slave, b_slave):
            tty.setraw(fd)
        self.a_name, self.b_name = os.ttyname(a_slave), os.ttyname(b_slave)
        self._slaves = (a_slave, b_slave)  # kept open so the masters never see EOF
        self.line_Bps = None if baud is None else baud / BITS_PER_BYTE
        self.forwarded = 0
        self.carried = {self.a_master: 0, self.b_master: 0}  # bytes read from each side
        self._stop = False
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        peer = {self.a_master: self.b_master, self.b_master: self.a_master}
        tokens = dict.fromkeys(peer, 0.0)
        last = time.monotonic()
        while not self._stop:
            now = time.monotonic()
            if self.line_Bps is not None:
                for fd in tokens:
                    cap = self.line_Bps * BURST_S
                    tokens[fd] = min(cap, tokens[fd] + (now - last) * self.line_Bps)
            last = now
            r, _, _ = select.select(list(peer), [], [], 0.01)
            moved = False
            for fd in r:
                n = 4096 if self.line_Bps is None else min(4096, int(tokens[fd]))
                if n <= 0:
                    continue
                try:
                    data = os.read(fd, n)
                except OSError:
                    continue
                half = max(1, len(data) // 2)
                for part in (data[:half], data[half:]):
                    if part:
                        os.write(peer[fd], part)
                self.forwarded += len(data)
                self.carried[fd] += len(data)
                tokens[fd] -= len(data)
                moved = True
            if r and not moved:
                time.sleep(0.002)  # bytes wait but the line is busy: let its time pass

    @property
    def a_to_b(self) -> int:
        return self.carried[self.a_master]

    def close(self) -> None:
        self._stop = True
        self._thread.join(2)
        for fd in (self.a_master, self.b_master, *self._slaves):
            os.close(fd)
