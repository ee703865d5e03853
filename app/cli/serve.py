"""`ridewatch serve`: the HTTP service (uvicorn), with an analysis worker and a webhook
deliverer in threads of the same process unless they run apart."""

from __future__ import annotations

from app.cli.database import database_url, open_database, service_errors, settings


def cmd_serve(args) -> int:
    """uvicorn, an analysis worker thread unless RIDEWATCH_WORKER_IN_PROCESS=false and a webhook
    deliverer thread unless RIDEWATCH_WEBHOOK_IN_PROCESS=false; several workers only with a
    session secret they share (each would draw its own)."""
    import uvicorn

    from app.analysis.config import WorkerSettings
    from app.analysis.worker import start_thread
    from app.ops.http_protocol import PROTOCOL_PATH, UVICORN_LOOP
    from app.ops.logging import log_config
    from app.ops.metrics import prepare_multiprocess
    from app.web.session import WebSettings, require_shared_secret
    from app.webhooks import deliverer

    with service_errors():  # a setting missing: the operator's to fix, in one line
        require_shared_secret(args.workers, settings(WebSettings))
    open_database().dispose()  # refuse to start on a database that is unreachable or behind
    worker_settings = settings(WorkerSettings)
    worker = (start_thread(database_url(), worker_settings)
              if worker_settings.in_process else None)
    service_settings = settings()
    delivery = (deliverer.start_thread(service_settings)
                if service_settings.webhook_in_process else None)
    prepare_multiprocess(args.workers)
    try:
        uvicorn.run("app.main:create_app", factory=True, host=args.host, port=args.port,
                    workers=args.workers, log_level=args.log_level,
                    log_config=log_config(args.log_level),
                    timeout_keep_alive=args.timeout_keep_alive,
                    limit_concurrency=args.limit_concurrency, http=PROTOCOL_PATH,
                    loop=UVICORN_LOOP)
    finally:
        for started in (worker, delivery):
            if started is not None:
                thread, stop = started
                stop.set()
                thread.join(30.0)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("serve", help="run the HTTP service (uvicorn)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--log-level", default="info")
    p.add_argument("--timeout-keep-alive", type=int, default=5, metavar="S",
                   help="close an idle keep-alive connection after S seconds")
    p.add_argument("--limit-concurrency", type=int, default=1000, metavar="N",
                   help="answer 503 beyond N open connections and tasks per worker")
    p.set_defaults(func=cmd_serve)
