"""Group commit: one writer thread per process stores the batches of concurrent uploads together.

Uploads hand their prepared batches to the :class:`BatchWriter` and await
their own outcome. The writer takes whatever has queued up (at most
``max_group`` batches) into one transaction, :func:`app.ingest.service.store_group`,
and commits once: one fsync (SQLite) or one WAL flush (PostgreSQL) for the
group instead of one per batch, while the event loop goes on parsing the
next uploads. An upload is answered only after the commit of its group.

Outcomes are per batch (stored, duplicate, conflict). If the database is
unavailable or locked, nothing of the group is kept and every batch of it
gets :class:`~app.core.errors.Unavailable` (503). Any other failure of a
group is retried one batch per transaction, so that only the batch that
fails, fails. The thread starts with the first upload and ends after
``idle_s`` without one.
"""

from __future__ import annotations

import asyncio
import threading
from dataclasses import dataclass, field

from app.core.db import Database
from app.core.errors import Unavailable
from app.ingest import service
from app.ingest.service import IngestResult, PreparedBatch

#: Most batches in one transaction (bounds a group's latency and memory).
MAX_GROUP = 32
#: The writer thread ends after this long without an upload, s.
IDLE_S = 1.0


@dataclass
class _Upload:
    prepared: PreparedBatch
    loop: asyncio.AbstractEventLoop
    future: asyncio.Future = field(init=False)

    def __post_init__(self) -> None:
        self.future = self.loop.create_future()

    def settle(self, outcome: IngestResult | BaseException) -> None:
        """Hand the outcome to the awaiting upload (from the writer thread)."""
        try:
            self.loop.call_soon_threadsafe(_settle, self.future, outcome)
        except RuntimeError:  # the event loop is closed: nobody is waiting any more
            pass


def _settle(future: asyncio.Future, outcome: IngestResult | BaseException) -> None:
    if future.done():  # the upload was cancelled (client gone); the outcome stands
        return
    if isinstance(outcome, BaseException):
        future.set_exception(outcome)
    else:
        future.set_result(outcome)


class BatchWriter:
    """The process's one writer of batches: ``await writer.store(prepared)``."""

    def __init__(self, database: Database, max_group: int = MAX_GROUP, idle_s: float = IDLE_S):
        self.database = database
        self.max_group = max_group
        self.idle_s = idle_s
        self._queue: list[_Upload] = []
        self._wakeup = threading.Condition()
        self._running = False

    async def store(self, prepared: PreparedBatch) -> IngestResult:
        """Store a batch once (in the next group commit); raises Conflict or Unavailable."""
        upload = _Upload(prepared, asyncio.get_running_loop())
        with self._wakeup:
            self._queue.append(upload)
            if self._running:
                self._wakeup.notify()
            else:
                self._running = True
                threading.Thread(target=self._run, name="ridewatch-batch-writer",
                                 daemon=True).start()
        return await upload.future

    def _run(self) -> None:
        while True:
            with self._wakeup:
                if not self._queue:
                    self._wakeup.wait(self.idle_s)
                if not self._queue:
                    self._running = False
                    return
                group = self._queue[:self.max_group]
                del self._queue[:self.max_group]
            outcomes = commit_group(self.database, [u.prepared for u in group])
            for upload, outcome in zip(group, outcomes):
                upload.settle(outcome)



def commit_group(database: Database, group: list[PreparedBatch]
                 ) -> list[IngestResult | BaseException]:
    """Store batches in one transaction; the outcome of each (a result or its error), in order.

    The database unavailable: nothing kept, Unavailable for all. Another
    failure: each batch again in a transaction of its own, so only the bad one fails.
    """
    try:
        with database.write() as session:
            return service.store_group(session, group)
    except Unavailable as exc:
        return [exc] * len(group)
    except Exception as exc:
        if len(group) == 1:
            return [exc]
        return [outcome for prepared in group for outcome in commit_group(database, [prepared])]
