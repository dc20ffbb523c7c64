"""Command line: upload trajectories, export datasets, train reward models and fetch their bundles.

    python -m clipwise_client projects
    python -m clipwise_client upload 3 run1.npz run2.npz --policy-name ppo --training-step 200000 --wait
    python -m clipwise_client export 3 -o dataset.zip --unanimous --no-equal --min-quality 0.7
    python -m clipwise_client train 3 --ensemble-size 3 --epochs 50 --bundle-dir bundles/latest
    python -m clipwise_client bundle 12 -o bundles/run-12

The server and token come from --url/--token or CLIPWISE_URL/CLIPWISE_TOKEN. Progress goes to
stderr, results (JSON) to stdout.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from clipwise_client.client import Client, ClipwiseApiError


def _progress(kind: str):
    last = [None]

    def show(state: dict) -> None:
        pct = state.get("progress")
        line = f"{kind} {state.get('id')}: {state.get('status')}" + (
            f" {pct:.0%}" if isinstance(pct, (int, float)) else ""
        )
        if state.get("epoch") is not None:
            line += f" epoch {state['epoch']}"
        if line != last[0]:
            print(line, file=sys.stderr, flush=True)
            last[0] = line

    return show


def _print(data) -> None:
    print(json.dumps(data, indent=2, default=str))


def _cmd_projects(client: Client, args) -> int:
    _print([{k: p[k] for k in ("id", "name", "environment", "n_segments", "n_preferences")} for p in client.projects()])
    return 0


def _cmd_upload(client: Client, args) -> int:
    results = []
    for path in args.files:
        meta = json.loads(args.metadata) if args.metadata else None
        t = client.upload_trajectory(
            args.project,
            Path(path),
            source=args.source,
            policy_name=args.policy_name,
            training_step=args.training_step,
            metadata=meta,
        )
        print(f"uploaded {path}: trajectory {t['id']}, {len(t['segments'])} segments", file=sys.stderr)
        if args.wait:
            t = client.wait_trajectory(t["id"], progress=_progress("trajectory"))
        results.append(t)
    _print(results)
    return 0


def _filters(args) -> dict:
    out = {}
    if args.unanimous:
        out["agreement"] = "unanimous"
    if args.no_equal:
        out["include_equal"] = False
    if args.include_incomparable:
        out["include_incomparable"] = True
    if args.min_quality is not None:
        out["min_annotator_quality"] = args.min_quality
    if args.voters != "all":
        out["voters"] = args.voters
    if args.after:
        out["created_after"] = args.after
    if args.before:
        out["created_before"] = args.before
    return out


def _cmd_export(client: Client, args) -> int:
    export = client.export_start(args.project, format=args.format, **_filters(args))
    print(f"export {export['id']} (version {export['version']}) started", file=sys.stderr)
    export = client.wait_export(export["id"], progress=_progress("export"))
    out = Path(args.output or f"clipwise-project-{args.project}-v{export['version']}.zip")
    client.download_export(export["id"], out)
    print(
        f"saved {out} ({export['counts']['preferences']} preferences, sha256 {export['sha256'][:12]}…)", file=sys.stderr
    )
    _print({**export, "path": str(out)})
    return 0


def _cmd_train(client: Client, args) -> int:
    params = {
        k: v
        for k, v in {
            "architecture": args.architecture,
            "ensemble_size": args.ensemble_size,
            "epochs": args.epochs,
        }.items()
        if v is not None
    }
    if args.params:
        params.update(json.loads(args.params))
    run = client.run_start(args.project, **params)
    print(f"run {run['id']} started", file=sys.stderr)
    if args.no_wait:
        _print(run)
        return 0
    run = client.wait_run(run["id"], progress=_progress("run"))
    if run["status"] == "succeeded" and args.bundle_dir:
        client.download_bundle(run["id"], args.bundle_dir)
        print(f"bundle saved in {args.bundle_dir}", file=sys.stderr)
    _print(run)
    return 0 if run["status"] == "succeeded" else 1


def _cmd_bundle(client: Client, args) -> int:
    client.download_bundle(args.run, args.output)
    print(f"bundle of run {args.run} saved in {args.output}", file=sys.stderr)
    return 0


def _cmd_status(client: Client, args) -> int:
    fetch = {"run": client.run, "export": client.export, "trajectory": client.trajectory}[args.kind]
    _print(fetch(args.id))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of `python -m clipwise_client`."""
    parser = argparse.ArgumentParser(prog="python -m clipwise_client", description=__doc__.split("\n\n")[0])
    parser.add_argument("--url", help="server, e.g. http://127.0.0.1:8000 (default $CLIPWISE_URL)")
    parser.add_argument("--token", help="API token (default $CLIPWISE_TOKEN)")
    sub = parser.add_subparsers(dest="command", required=True)

    sub.add_parser("projects", help="list projects").set_defaults(func=_cmd_projects)

    p = sub.add_parser("upload", help="upload trajectory .npz files")
    p.add_argument("project", type=int)
    p.add_argument("files", nargs="+")
    p.add_argument("--source", default="policy", choices=["random", "scripted", "policy", "teleop", "upload"])
    p.add_argument("--policy-name", default="")
    p.add_argument("--training-step", type=int)
    p.add_argument("--metadata", help="a JSON object stored with each trajectory")
    p.add_argument("--wait", action="store_true", help="wait until the clips are rendered")
    p.set_defaults(func=_cmd_upload)

    p = sub.add_parser("export", help="export a dataset: start, wait, download")
    p.add_argument("project", type=int)
    p.add_argument("-o", "--output", help="zip to write (default clipwise-project-P-vN.zip)")
    p.add_argument("--format", default="jsonl", choices=["jsonl", "parquet"])
    p.add_argument("--unanimous", action="store_true", help="only pairs where every vote agreed")
    p.add_argument("--no-equal", action="store_true", help="drop 'about equal' outcomes")
    p.add_argument(
        "--include-incomparable", action="store_true", help="keep can't-tell and split pairs (analysis only)"
    )
    p.add_argument("--min-quality", type=float, help="minimum annotator agreement with the majority, 0..1")
    p.add_argument(
        "--voters",
        default="all",
        choices=["all", "human", "synthetic"],
        help="human: only pairs no synthetic annotator voted on; synthetic: only pairs they alone labelled",
    )
    p.add_argument("--after", help="only preferences aggregated at or after this ISO time")
    p.add_argument("--before", help="only preferences aggregated before this ISO time")
    p.set_defaults(func=_cmd_export)

    p = sub.add_parser("train", help="start reward-model training and wait for it")
    p.add_argument("project", type=int)
    p.add_argument("--architecture", choices=["mlp", "resnet18"])
    p.add_argument("--ensemble-size", type=int)
    p.add_argument("--epochs", type=int)
    p.add_argument("--params", help="more run parameters as a JSON object")
    p.add_argument("--no-wait", action="store_true")
    p.add_argument("--bundle-dir", help="download the bundle here when the run succeeds")
    p.set_defaults(func=_cmd_train)

    p = sub.add_parser("bundle", help="download a run's reward-model bundle")
    p.add_argument("run", type=int)
    p.add_argument("-o", "--output", required=True, help="directory to unpack it into")
    p.set_defaults(func=_cmd_bundle)

    p = sub.add_parser("status", help="show a run, export or trajectory")
    p.add_argument("kind", choices=["run", "export", "trajectory"])
    p.add_argument("id", type=int)
    p.set_defaults(func=_cmd_status)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (2 for a refusal by the server, with its message)."""
    args = build_parser().parse_args(argv)
    try:
        client = Client(args.url, args.token)
        return args.func(client, args)
    except ClipwiseApiError as exc:
        field = f" (field {exc.field})" if exc.field else ""
        print(f"error: {exc.detail}{field} [{exc.status} {exc.code}]", file=sys.stderr)
        return 2
    except (ValueError, TimeoutError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
