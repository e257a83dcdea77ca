"""Real time: the files the vehicle keeps (the mission, fence and rally lists, home) written off
the control loop, as ArduPilot's StorageManager and PX4's dataman write from their own threads.

An atomic write (autopilot.lib.atomic: temp file, fsync, rename, fsync of the directory)
measured 3.5-5.8 ms of wall time on the project's machine inside one MISSION_ITEM_INT (the
upload's last item) or the arming command (home persisted), where the control period at
``--speed 8`` is 2.5 ms: two periods missed each time (autopilot.vehicle.rt_trace). A
:class:`BackgroundWriter` does those writes in order on one thread (an fsync waits without
the interpreter's lock, so the loop runs on meanwhile); the text is made by the caller. The
upload is acknowledged before its file is on disk (as ArduPilot acknowledges a mission held in
its storage's RAM copy, flushed later); a write that fails is told afterwards, by STATUSTEXT
(``errors``), and the mission in force is the uploaded one either way. Lockstep keeps the
writes in line (an upload whose file cannot be written is refused there).
"""

from __future__ import annotations

import queue
import threading
from collections.abc import Callable, Sequence
from pathlib import Path

from autopilot.lib.atomic import atomic_write, backup_path
from autopilot.mission import MissionItem
from autopilot.mission_store import MissionStore, waypoints_text


class BackgroundWriter:
    """Files written in order on one daemon thread; ``errors`` collects what failed."""

    def __init__(self) -> None:
        self._jobs: queue.SimpleQueue[tuple[str, Callable[[], None]] | None] = \
            queue.SimpleQueue()
        self._errors: list[str] = []
        self._lock = threading.Lock()
        self._thread = threading.Thread(target=self._run, name="storage-writer", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while (job := self._jobs.get()) is not None:
            what, fn = job
            try:
                fn()
            except Exception as e:  # noqa: BLE001  (told, and the thread writes on)
                with self._lock:
                    self._errors.append(f"{what} not saved: "
                                        f"{getattr(e, 'strerror', None) or e}")

    def write(self, path: Path, data: bytes, what: str) -> None:
        """path replaced atomically by data, later, after every write submitted before."""
        self._jobs.put((what, lambda: atomic_write(path, data)))

    def errors(self) -> list[str]:
        """The failures since the last call."""
        with self._lock:
            out, self._errors = self._errors, []
        return out

    def close(self, timeout_s: float = 10.0) -> None:
        """Every write submitted done (up to timeout_s), the thread ended."""
        if self._thread.is_alive():
            self._jobs.put(None)
            self._thread.join(timeout_s)


class DeferredMissionStore(MissionStore):
    """A MissionStore whose saves go through a BackgroundWriter (the backup copy first, then
    the file, as MissionStore.save writes them)."""

    def __init__(self, path: Path | str | None, writer: BackgroundWriter) -> None:
        super().__init__(path)
        self.writer = writer

    def save(self, items: Sequence[MissionItem], px4_numbering: bool = False) -> None:
        if self.path is None:
            return
        data = waypoints_text(items, px4_numbering).encode("ascii")
        self.writer.write(backup_path(self.path), data, f"mission file {self.path.name}")
        self.writer.write(self.path, data, f"mission file {self.path.name}")
