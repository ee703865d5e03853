"""`ridewatch export samples|windows|faults`: a vehicle's stored data as a CSV or Parquet file,
read from the configured database through the service the export API streams
(:mod:`app.export.service`), so the rows and their columns are the API's."""

from __future__ import annotations

import datetime as dt
import json
import sys

from app.cli.options import aware_time, output_file

WHAT = ("samples", "windows", "faults")


def cmd_export(args) -> int:
    from app.cli.database import open_database, service_errors, settings
    from app.export import service

    database = open_database()
    try:
        with service_errors():
            if args.what == "samples":
                export = service.samples(database, args.vehicle_id, args.since, args.until,
                                         args.format,
                                         dt.timedelta(hours=settings().export_max_span_h))
            else:
                export = service.table(database, args.vehicle_id, args.what, args.since,
                                       args.until, args.format)
            path = args.out or output_file(export.filename)
            size = 0
            with open(path, "wb") as out:
                for part in export.content:
                    size += out.write(part)
    finally:
        database.dispose()
    summary = {"file": str(path), "what": args.what, "vehicle_id": args.vehicle_id,
               "format": args.format, "bytes": size}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"wrote {path} ({size:,} bytes)", file=sys.stderr)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("export", help="a vehicle's samples, windows or faults as a file")
    p.add_argument("what", choices=WHAT)
    p.add_argument("vehicle_id")
    p.add_argument("--from", dest="since", type=aware_time, required=True, metavar="T",
                   help="data time, inclusive (ISO 8601 with a zone)")
    p.add_argument("--to", dest="until", type=aware_time, required=True, metavar="T",
                   help="data time, exclusive")
    p.add_argument("--format", choices=("csv", "parquet"), default="csv")
    p.add_argument("--out", type=output_file, metavar="FILE",
                   help="where to write (default: VEHICLE_WHAT_FROM_TO.FORMAT here)")
    p.add_argument("--json", action="store_true", help="the summary as JSON on stdout")
    p.set_defaults(func=cmd_export)
