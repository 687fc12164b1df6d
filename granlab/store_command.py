"""``granlab store ls|show|verify|rm STORE``: look into a result store and tidy it.

::

    granlab store ls STORE [--study NAME] [--json]     one line per run: key, status, size, swept values, scene
    granlab store show STORE KEY [--json]              one run's record and its dataset's dimensions
    granlab store verify STORE                         every complete run's dataset against its SHA-256
    granlab store rm STORE KEY... [--status S] [--yes] remove runs (asks first, unless --yes)

KEY is a run key or a unique prefix of at least 4 hex digits.  ``verify`` exits 1 when a
run is broken; ``rm`` refuses without ``--yes`` when it cannot ask (stdin is not a
terminal).  Problems a user can cause are one ``granlab: error:`` line and exit status 2.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from .store import STATUSES, Store, StoreError

EXIT_FAILURE = 1
EXIT_USAGE = 2


def add_parser(sub) -> None:
    store = sub.add_parser(
        "store",
        help="list, show, verify or remove the runs of a result store",
        description="Look into a result store: list its runs (key, status, size, swept values, scene), show one "
        "run's record, verify every dataset against its recorded SHA-256, or remove runs.",
    )
    actions = store.add_subparsers(dest="action", metavar="ACTION", required=True)

    def action(name, help_text):
        parser = actions.add_parser(name, help=help_text, description=help_text[0].upper() + help_text[1:] + ".")
        parser.add_argument("store", metavar="STORE", help="result store folder")
        return parser

    ls = action("ls", "one line per run: key, status, size, swept values, scene")
    ls.add_argument("--study", metavar="NAME", help="only the runs of this study")
    ls.add_argument("--json", action="store_true", help="the records as a JSON list")
    show = action("show", "one run's record and its dataset's dimensions")
    show.add_argument("key", metavar="KEY", help="a run key, or a unique prefix of 4 or more hex digits")
    show.add_argument("--json", action="store_true", help="the record as JSON")
    action("verify", "check every complete run's dataset against its recorded size and SHA-256")
    rm = action("rm", "remove runs (dataset and record); asks first unless --yes")
    rm.add_argument("key", metavar="KEY", nargs="*", help="run keys or unique prefixes")
    rm.add_argument("--status", metavar="STATUS", action="append", default=[], choices=STATUSES,
                    help=f"also every run with this status ({', '.join(STATUSES)}); repeatable")
    rm.add_argument("-y", "--yes", action="store_true", help="do not ask")


def _error(message: str) -> None:
    print(f"granlab: error: {message}", file=sys.stderr)


def main(args) -> int:
    path = Path(args.store).expanduser()
    if not path.is_dir():
        _error(f"{path}: not a result store folder" + (" (it is a file)" if path.exists() else " (no such folder)"))
        return EXIT_USAGE
    store = Store(path, verify=args.action == "verify")
    try:
        return {"ls": _ls, "show": _show, "verify": _verify, "rm": _rm}[args.action](store, args)
    except StoreError as e:
        _error(str(e))
        return EXIT_USAGE


def _size(n) -> str:
    if n is None:
        return "-"
    for unit in ("B", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    return str(n)  # pragma: no cover


def scene_summary(record: dict) -> str:
    """The scene of a record in a few words: container, grid, steps, solver, fill."""
    config = record.get("config") or {}
    container = config.get("container") or {}
    rotation = config.get("rotation") or {}
    return (f"{container.get('kind', '?')} n={(config.get('grid') or {}).get('n', '?')} "
            f"{rotation.get('revolutions', '?')} rev x {rotation.get('steps_per_revolution', '?')} steps "
            f"{(config.get('solver') or {}).get('kind', '?')} fill={(config.get('material') or {}).get('fill', '?')}")


def _swept(record: dict) -> str:
    swept = record.get("swept") or {}
    return ", ".join(f"{k}={json.dumps(v) if not isinstance(v, str) else v}" for k, v in swept.items())


def _ls(store: Store, args) -> int:
    records = sorted((r for r in store.records() if args.study is None or r.get("study") == args.study),
                     key=lambda r: (str(r.get("study", "")), str(r.get("name", "")), r["key"]))
    if args.json:
        print(json.dumps(records, indent=1, default=str))
        return 0
    for r in records:
        swept = _swept(r)
        print(f"{r['key']}  {r.get('status', '?'):<11} {_size(r.get('file_size')):>9}  "
              f"{r.get('name', '')}{f' [{swept}]' if swept else ''}  {scene_summary(r)}")
        if r.get("error"):
            print(f"    {r['error']}")
    counts = {}
    for r in records:
        counts[r.get("status", "?")] = counts.get(r.get("status", "?"), 0) + 1
    total = sum(r.get("file_size") or 0 for r in records)
    listed = ", ".join(f"{n} {s}" for s, n in sorted(counts.items())) or "none"
    print(f"{len(records)} run{'s' if len(records) != 1 else ''} in {store.path}: {listed}; {_size(total)}")
    return 0


def _show(store: Store, args) -> int:
    key = store.find(args.key)
    record = store.record(key)
    if args.json:
        print(json.dumps(record, indent=1, sort_keys=True, default=str))
        return 0
    for name in ("key", "status", "error", "study", "name", "swept", "source", "started", "finished",
                 "wall_seconds", "n_steps", "unconverged_steps", "file", "file_size", "file_sha256", "host"):
        if name in record:
            value = record[name]
            print(f"{name:<18} {json.dumps(value) if isinstance(value, (dict, list)) else value}")
    print(f"{'scene':<18} {scene_summary(record)}")
    print(f"{'versions':<18} {json.dumps(record.get('versions', {}), sort_keys=True)}")
    if record.get("status") == "complete":
        with store.open(key) as ds:
            sizes = ", ".join(f"{k} {v}" for k, v in ds.sizes.items())
        print(f"{'dataset':<18} {store.path_for(key)} ({sizes})")
    return 0


def _verify(store: Store, args) -> int:
    records = store.records()
    broken = 0
    checked = 0
    for r in records:
        if r.get("status") == "broken":
            broken += 1
            print(f"BROKEN  {r['key']}  {r.get('name', '')}: {r['error']}")
        elif r.get("status") == "complete":
            checked += 1
            how = "SHA-256" if r.get("file_sha256") else "readable (no checksum recorded)"
            print(f"ok      {r['key']}  {r.get('name', '')}  ({_size(r.get('file_size'))}, {how})")
    others = len(records) - checked - broken
    print(f"verified {checked + broken} datasets in {store.path}: {checked} ok, {broken} broken"
          f"{f'; {others} runs not complete (nothing to verify)' if others else ''}"
          f"{'; `granlab study` reruns broken runs, `granlab store rm --status broken` removes them' if broken else ''}")
    return EXIT_FAILURE if broken else 0


def _rm(store: Store, args) -> int:
    keys = [store.find(k) for k in args.key]
    if args.status:
        keys += [r["key"] for r in store.records() if r.get("status") in args.status]
    keys = list(dict.fromkeys(keys))
    if not keys:
        _error(f"{store.path}: rm: name the runs to remove (KEY ... or --status STATUS)")
        return EXIT_USAGE
    records = {k: store.record(k) or {} for k in keys}
    size = sum(records[k].get("file_size") or 0 for k in keys)
    for k in keys:
        print(f"  {k}  {records[k].get('status', '?'):<11} {records[k].get('name', '')}  {scene_summary(records[k])}")
    if not args.yes:
        if not (sys.stdin and sys.stdin.isatty()):
            _error(f"{store.path}: rm: would remove {len(keys)} run(s); give --yes to confirm "
                   "(stdin is not a terminal to ask on)")
            return EXIT_USAGE
        answer = input(f"remove {len(keys)} run{'s' if len(keys) != 1 else ''} ({_size(size)}) from {store.path}? [y/N] ")
        if answer.strip().lower() not in ("y", "yes"):
            print("nothing removed")
            return 0
    removed = 0
    for k in keys:
        if store.remove(k):
            removed += 1
        else:
            print(f"  busy     {k}: another process holds this run; not removed")
    print(f"removed {removed} run{'s' if removed != 1 else ''} from {store.path}")
    return 0 if removed == len(keys) else EXIT_FAILURE
