"""Rules of batch re-analysis: plan a job, the per-vehicle task, the switch-over, pruning.

**Versions.** A job writes its windows and faults under its own version,
``DETECTOR_VERSION + "+r<job_id>"``, next to the results in use, which it never touches. A
vehicle's *active version* is its detector state row's ``detector_version``: the online worker
writes under it and the health and faults queries read it (:mod:`app.analysis.readback`).

**Tasks.** A vehicle is one task (its baseline and decision chains are sequential in data time). A
task carries keys only (database URL, job id, vehicle id) and reads its data itself, in chunks of
``CHUNK_WINDOWS`` windows planned exactly as the online worker plans them
(:func:`app.analysis.assembly.plan_runs`) and analysed by the online worker's own step
(:func:`app.analysis.step.analyse_runs`), so the same data and state give the same windows and
faults. Each chunk is ONE write transaction: its windows and faults (upserts keyed by vehicle,
position or fault key, window start and version) and the task's state handed on (guarded by the
task's chunk count). A job killed at any point resumes from the last stored chunk; a chunk
redone after a crash rewrites the same rows.

**Start state.** Without ``since`` the task replays the vehicle's data from its first batch with
a fresh state (the baseline is learned from the first 10 minutes of moving data, as online).
From ``since`` on, the baseline in use is kept (if it is ready) with fresh decision chains;
``rebaseline`` learns it again from ``since``. A wheelbase the vehicle learned
(:mod:`detectors.wheelbase`) is kept either way: the parameters in force hold it, and the
replay's baseline is learned against them.

**Lease.** A running job is held by one runner (``runner``), which renews ``heartbeat_at`` every
quarter of RIDEWATCH_REANALYSIS_STALE_AFTER_S; a lease older than that is its runner's death:
the job reads ``failed`` and any runner may take it over (one guarded UPDATE decides), and the
in-process analysis worker of ``serve`` does (:func:`take_over_orphaned_jobs`). A runner that
only stalled finds its next renewal matching no row and stops (Conflict, the job left to the
new holder); the switch-over renews the lease first in its own transaction, so only the
holder switches over.

**Expired periods.** A period whose raw samples retention deleted (it starts before the
vehicle's retention mark, which retention writes with every deletion) is refused (``since``
named, when creating the job, when it starts, and at the switch-over, since retention may run
while the job does): re-analysed, it would read as missing data and erase the windows and
faults in use. The job fails instead, and the results in use stay as they are.

**Switch-over.** When every task is done, ONE write transaction makes each vehicle's task state
its detector state under the job's version (revision raised, so an online step computed on the
old state is dropped and redone), keeps acknowledged the open faults acknowledged under the old
version, queues the data after the job's end (``until``, or data stored since the job started)
for the online worker, accounts the batches read in the ledger, and marks the job done. Until
that commit every query reads the old version; after it, the new one. Old versions stay until
:func:`prune`.
"""

from __future__ import annotations

import datetime as dt
import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from sqlalchemy.orm import Session

from app.analysis import repository as analysis
from app.analysis.assembly import plan_runs
from app.analysis.step import Snapshot, analyse_runs, read_run
from app.core.db import Database
from app.core.errors import Conflict, InvalidInput, NotFound
from app.jobs import executors, repository
from app.jobs.config import ReanalysisSettings
from app.jobs.schemas import JobOut, JobProgress, JobSummary, ReanalysisIn
from app.models import ReanalysisJob, ReanalysisTask, utcnow
from app.vehicles.repository import vehicle_exists
from app.vehicles.service import registered_parameters
from app.work import repository as work
from app.work.repository import runner_id
from detectors.baseline import Baseline
from detectors.decision import DetectorState
from detectors.identification import CornerIdentification
from detectors.version import DETECTOR_VERSION

log = logging.getLogger(__name__)
#: Windows (60 s) analysed per chunk of a task: bounds memory (a 1 kHz corner is 1 MB a
#: window) and the work lost to a crash; the state is handed on between chunks.
CHUNK_WINDOWS = 20
#: Windows planned at most in one look at a vehicle's data (its whole history, in practice).
_PLAN_ALL = 10**9


def job_version(job_id: int) -> str:
    """The version label of a job's results."""
    return f"{DETECTOR_VERSION}+r{job_id}"


# --- jobs -------------------------------------------------------------------------------------

def create_job(session: Session, request: ReanalysisIn, requested_by: str | None = None,
               resume: bool = False) -> ReanalysisJob:
    """A queued job for ``request`` (vehicles checked). ``resume``: an unfinished job asking for
    the same is returned instead, so starting a killed job again carries it on."""
    vehicles = sorted(set(request.vehicles)) if request.vehicles else None
    for i, vehicle_id in enumerate(request.vehicles or ()):
        if not vehicle_exists(session, vehicle_id):
            raise InvalidInput(f"no vehicle {vehicle_id!r}", field=f"vehicles[{i}]")
    _refuse_expired(session, vehicles or repository.vehicles_with_data(session), request.since)
    # a calibration of a vehicle the job covers, committing meanwhile, holds its state row:
    # the job waits for it (and then analyses against it), or it sees the job and refuses
    analysis.lock_states(session, vehicles)
    values = {"vehicles": vehicles, "since": request.since, "until": request.until,
              "rebaseline": request.rebaseline}
    if resume:
        for job in repository.unfinished_jobs(session):
            if {k: getattr(job, k) for k in values} == values:
                return job
    return repository.insert_job(session, job_version, requested_by=requested_by, **values)


def _refuse_expired(session: Session, vehicles: Sequence[str], since: dt.datetime | None
                    ) -> None:
    """InvalidInput on ``since`` if retention deleted raw data of the period for a vehicle
    (the period starts before the vehicle's retention mark, :mod:`app.ops.retention`).

    Re-analysed, such a period would read as missing data (dropout windows) and its faults
    would vanish under the new version; its results in use are kept instead, and the error
    says from when the data is whole again.
    """
    for vehicle_id in vehicles:
        expired = repository.expired_through(session, vehicle_id, since)
        if expired is not None:
            raise InvalidInput(
                f"raw data of {vehicle_id!r} through {expired.isoformat()} was deleted by "
                f"retention (its results are kept); re-analyse from since={expired.isoformat()} "
                "on", field="since")


def job_status(session: Session, job_id: int, stale_after_s: float | None = None) -> JobOut:
    """The job as stored; a running job whose lease expired (``stale_after_s``, by default
    RIDEWATCH_REANALYSIS_STALE_AFTER_S) is reported failed: its runner died."""
    job = repository.get_job(session, job_id)
    if job is None:
        raise NotFound(f"no re-analysis job {job_id}", field="job_id")
    status, error = job.status, job.error
    stale_before = _stale_before(stale_after_s)
    if status == "running" and (job.heartbeat_at is None or job.heartbeat_at < stale_before):
        status = "failed"
        error = (f"interrupted: its runner {job.runner} stopped renewing its lease (last at "
                 f"{job.heartbeat_at}); a service's analysis worker takes it over, or "
                 f"`ridewatch reanalyze --job {job_id}` resumes it")
    progress = None
    if status == "running":
        done, total, windows_done, windows_total, _ = repository.progress(session, job_id)
        progress = JobProgress(vehicles_done=done, vehicles_total=total,
                               windows_done=windows_done, windows_total=windows_total)
    return JobOut(job_id=job.job_id, status=status, version=job.version,
                  vehicles=job.vehicles, since=job.since, until=job.until,
                  rebaseline=job.rebaseline, created_at=job.created_at,
                  started_at=job.started_at, finished_at=job.finished_at, progress=progress,
                  summary=JobSummary(**job.summary) if job.summary else None, error=error)


def _stale_before(stale_after_s: float | None) -> dt.datetime:
    """Leases renewed before this time have expired."""
    if stale_after_s is None:
        stale_after_s = ReanalysisSettings().stale_after_s
    return utcnow() - dt.timedelta(seconds=stale_after_s)


def run_job(database_url: str, job_id: int, workers: int | None = None,
            dask_address: str | None = None,
            on_progress: Callable[[JobProgress], None] | None = None,
            stale_after_s: float | None = None) -> JobOut:
    """Run (or resume) a job to the end: plan its tasks, run the pending ones on ``workers``
    processes (0: in this process) or the Dask scheduler at ``dask_address``, switch over.

    The job is held under a lease (``runner``, ``heartbeat_at``) renewed every quarter of
    ``stale_after_s`` while it runs; a job running under a live lease elsewhere is Conflict.
    A failing task fails the job (``error`` says why) and is raised; running the job again
    resumes it. ``on_progress`` is called about five times a second with the progress.
    """
    database = Database.from_url(database_url)
    started = time.monotonic()
    runner = runner_id()
    stale_after_s = stale_after_s or ReanalysisSettings().stale_after_s
    renewed = [started]
    try:
        with database.write() as session:
            pending = _start(session, job_id, runner, _stale_before(stale_after_s))

        def tick() -> None:
            if time.monotonic() - renewed[0] >= stale_after_s / 4:
                with database.write() as session:
                    _hold(session, job_id, runner)
                renewed[0] = time.monotonic()
            if on_progress is not None:
                with database.read() as session:
                    done, total, windows_done, windows_total, _ = repository.progress(session,
                                                                                      job_id)
                on_progress(JobProgress(vehicles_done=done, vehicles_total=total,
                                        windows_done=windows_done, windows_total=windows_total))

        tick()
        executors.run_all(reanalyse_vehicle, [(database_url, job_id, v) for v in pending],
                          workers, dask_address, tick)
        with database.write() as session:
            _switch_over(session, job_id, runner, wall_s=time.monotonic() - started)
        with database.read() as session:
            return job_status(session, job_id, stale_after_s)
    except Conflict:
        raise  # held by a live runner (or taken over from this one): the job is its
    except BaseException as exc:
        with database.write() as session:
            repository.update_job(session, job_id, held_by=runner, status="failed",
                                  finished_at=utcnow(),
                                  error=f"{type(exc).__name__}: {exc}"[:2000])
        raise
    finally:
        release_databases(database_url)
        database.dispose()


def _start(session: Session, job_id: int, runner: str, stale_before: dt.datetime) -> list[str]:
    """Take the job's lease, create its tasks (windows planned) if new; the pending vehicles."""
    job = repository.get_job(session, job_id)
    if job is None:
        raise NotFound(f"no re-analysis job {job_id}", field="job_id")
    if job.status == "done":
        raise InvalidInput(f"job {job_id} is done already", field="job_id")
    if not repository.claim_job(session, job_id, runner, stale_before):
        raise Conflict(f"job {job_id} is running in {job.runner} (lease renewed at "
                       f"{job.heartbeat_at})", field="job_id")
    vehicles = job.vehicles or repository.vehicles_with_data(session)
    _refuse_expired(session, vehicles, job.since)  # retention may have run since
    known = {t.vehicle_id for t in repository.tasks(session, job_id)}
    repository.insert_tasks(session, [
        {"job_id": job_id, "vehicle_id": v, "status": "pending", "chunks": 0,
         "windows_total": _planned_windows(session, job, v), "windows": 0, "opened": 0,
         "resolved": 0, "cpu_s": 0.0, "updated_at": utcnow()} for v in vehicles if v not in known])
    return [t.vehicle_id for t in repository.tasks(session, job_id) if t.status == "pending"]


def _hold(session: Session, job_id: int, runner: str) -> None:
    """Renew the job's lease, or Conflict if ``runner`` lost it: a runner that stalled past
    the stale limit was taken over, and the job is the new runner's (this one stops)."""
    if not repository.renew_lease(session, job_id, runner):
        raise Conflict(f"job {job_id} was taken over by another runner (this one, {runner}, "
                       "stalled past its lease)", field="job_id")


def start_in_thread(database_url: str, job_id: int, settings: ReanalysisSettings) -> None:
    """Run the job in a daemon thread of this process (a failure is recorded on the job)."""
    def run() -> None:
        try:
            run_job(database_url, job_id, settings.workers, settings.dask_address,
                    stale_after_s=settings.stale_after_s)
        except Exception:  # noqa: BLE001 - recorded on the job (or held by another runner)
            log.exception("re-analysis job %d did not finish here", job_id)

    threading.Thread(target=run, name=f"ridewatch-reanalysis-{job_id}", daemon=True).start()


def take_over_orphaned_jobs(database: Database, settings: ReanalysisSettings) -> list[int]:
    """Resume, in threads of this process, the running jobs whose runner died (lease expired);
    the lease decides between processes that try at once. The jobs started."""
    with database.read() as session:
        orphaned = repository.orphaned_jobs(session, _stale_before(settings.stale_after_s))
    url = database.engine.url.render_as_string(hide_password=False)
    for job_id in orphaned:
        start_in_thread(url, job_id, settings)
    return orphaned


def _spans(session: Session, job: ReanalysisJob, vehicle_id: str, cursor: dt.datetime | None):
    spans = analysis.batch_spans_after(session, vehicle_id, cursor, utcnow())
    return [s for s in spans if job.until is None or s.ended_at <= job.until]


def _planned_windows(session: Session, job: ReanalysisJob, vehicle_id: str) -> int:
    runs, _ = plan_runs(job.since, _spans(session, job, vehicle_id, job.since), _PLAN_ALL)
    return sum(r.n_windows for r in runs)


# --- the task ---------------------------------------------------------------------------------

@dataclass(frozen=True)
class TaskOutcome:
    """What a task did in this run (a resumed task counts only its remaining chunks)."""

    vehicle_id: str
    chunks: int
    windows: int
    cpu_s: float


def reanalyse_vehicle(database_url: str, job_id: int, vehicle_id: str) -> TaskOutcome:
    """The task: analyse one vehicle's data for the job, chunk by chunk, from where it stands."""
    database = _database(database_url)
    chunks = windows = 0
    cpu_start = time.process_time()
    while True:
        cpu0 = time.process_time()
        with database.read() as session:
            job = repository.get_job(session, job_id)
            task = repository.get_task(session, job_id, vehicle_id)
            if task is None or task.status == "done":
                break
            snapshot = _task_snapshot(session, job, task)
            params, band_m = registered_parameters(session, vehicle_id)
            runs, more = plan_runs(snapshot.cursor, _spans(session, job, vehicle_id,
                                                           snapshot.cursor), CHUNK_WINDOWS)
            channels = analysis.corner_channels(session, vehicle_id)
            streams = [read_run(session, vehicle_id, channels, run) for run in runs]
        corners = sorted({p for _, p in channels if p is not None})
        result = analyse_runs(vehicle_id, runs, streams, corners, snapshot, params,
                              f"reanalysis:{job_id}", wheelbase_band_m=band_m)
        n_windows = sum(r.n_windows for r in runs)
        state = result.state_values()
        values = {"state": state["state"], "warm_start": state["warm_start"],
                  "analyzed_through": result.cursor, "status": "pending" if more else "done"}
        with database.write() as session:
            if repository.store_chunk(session, job_id, vehicle_id, task.chunks, values, n_windows,
                                      result.opened, result.resolved,
                                      time.process_time() - cpu0):
                analysis.upsert_windows(session, result.windows)
                analysis.upsert_faults(session, result.faults)
        chunks, windows = chunks + 1, windows + n_windows
    return TaskOutcome(vehicle_id, chunks, windows, time.process_time() - cpu_start)


def _task_snapshot(session: Session, job: ReanalysisJob, task: ReanalysisTask) -> Snapshot:
    """Where the task stands: its handed-on state, or the start state (module docstring)."""
    if task.state is not None:
        warm = {p: CornerIdentification.from_dict(d) for p, d in task.warm_start.items()}
        return Snapshot(None, DetectorState.from_dict(task.state), warm, task.analyzed_through,
                         job.version)
    record = analysis.get_state(session, task.vehicle_id)
    if record is None:
        return Snapshot(None, DetectorState(), {}, job.since, job.version)
    in_use = DetectorState.from_dict(record.state)
    keep = job.since is not None and not job.rebaseline and in_use.baseline.ready
    start = DetectorState(baseline=in_use.baseline if keep else Baseline(), wheelbase=(
        in_use.wheelbase if keep
        else in_use.wheelbase.kept(registered_parameters(session, task.vehicle_id)[1])))
    return Snapshot(None, start, {}, job.since, job.version)


# --- switch-over ------------------------------------------------------------------------------

def _switch_over(session: Session, job_id: int, runner: str, wall_s: float) -> None:
    """Every vehicle of the job with data analysed onto the job's version, and the job done:
    only by the runner that holds the job, checked first in the same transaction."""
    _hold(session, job_id, runner)
    job = repository.get_job(session, job_id)
    all_tasks = repository.tasks(session, job_id)
    if any(t.status != "done" for t in all_tasks):
        raise RuntimeError(f"job {job_id}: tasks still pending; run it again to resume")
    # retention may have deleted data the tasks then read as missing: fail, keep what is in use
    _refuse_expired(session, [t.vehicle_id for t in all_tasks], job.since)
    switched = 0
    for task in all_tasks:
        if task.state is None or task.analyzed_through is None:
            continue  # no whole window of data: the vehicle keeps its version
        state = DetectorState.from_dict(task.state)
        old_version = analysis.active_version(session, task.vehicle_id)
        repository.switch_state(session, task.vehicle_id, {
            "detector_version": job.version, "state": task.state, "warm_start": task.warm_start,
            "analyzed_through": task.analyzed_through,
            "baseline_status": state.baseline.status,
            "baseline_progress_s": state.baseline.progress_s})
        if old_version is not None:
            repository.carry_acknowledgements(session, task.vehicle_id, old_version, job.version)
        end = repository.data_end(session, task.vehicle_id)
        if end is not None and end > task.analyzed_through:
            work.enqueue(session, task.vehicle_id, task.analyzed_through, end)
        repository.account_batches(session, task.vehicle_id, job.since, task.analyzed_through,
                                   job.started_at)
        switched += 1
    _, total, windows, _, cpu_s = repository.progress(session, job_id)
    summary = JobSummary(version=job.version, vehicles=total, switched=switched, windows=windows,
                         faults_opened=sum(t.opened for t in all_tasks),
                         faults_resolved=sum(t.resolved for t in all_tasks),
                         cpu_s=round(cpu_s, 3), wall_s=round(wall_s, 3))
    repository.update_job(session, job_id, status="done", finished_at=utcnow(),
                          summary=summary.model_dump(), error=None)


# --- versions ---------------------------------------------------------------------------------

def prune(session: Session, vehicle_ids: Sequence[str] | None = None) -> tuple[int, int]:
    """Delete the results of versions no vehicle uses any more; (windows, faults) deleted."""
    return repository.prune(session, vehicle_ids)


# --- one engine per process and database, shared by the tasks it runs ------------------------

_databases: dict[str, Database] = {}
_databases_lock = threading.Lock()


def _database(database_url: str) -> Database:
    with _databases_lock:
        if database_url not in _databases:
            _databases[database_url] = Database.from_url(database_url)
        return _databases[database_url]


def release_databases(database_url: str) -> None:
    """Close this process's task engine on ``database_url`` (tasks run in-process are done)."""
    with _databases_lock:
        database = _databases.pop(database_url, None)
    if database is not None:
        database.dispose()
