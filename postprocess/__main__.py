"""Command line: ``python -m postprocess summary RUN_DIR [--json]``,
``python -m postprocess figures RUN_DIR [--out DIR]`` and
``python -m postprocess modes RUN_DIR... [--csv FILE]`` (one line per run: torques, mode, speed).

Exit codes: 0 success, 2 bad input (no run.h5, not a run file, too few frames, bad arguments).
"""
from __future__ import annotations

import argparse
import json
import sys

from ibsolver.kinematics import SUMMARY_TURNS
from postprocess.data import RunError

__all__ = ["main"]


def _g(x) -> str:
    """A number, or a list of them, to 3 significant digits ("n/a" for None)."""
    if x is None:
        return "n/a"
    if isinstance(x, (list, tuple)):
        return "[" + ", ".join(_g(v) for v in x) + "]"
    return f"{x:.3g}" if isinstance(x, (int, float)) else str(x)


def _print_text(s: dict) -> None:
    print(f"run        {s['run']}  ({s['n_frames']} frames, t_end {s['t_end']:.4g} s)")
    w = s["window"]
    print(f"window     {w['t0']:.4g} .. {w['t1']:.4g} s  (motor turns {_g(w['motor_turns'])})")
    if s["steady_state"]:
        print(f"speed      {s['speed_um_per_s']:+.3f} um/s (+ body-first)")
        print(f"motors     {', '.join(f'{r:+.1f}' for r in s['motor_rate_hz'])} Hz; "
              f"body {s['body_rate_hz']:+.1f} Hz")
    else:      # the window's means are in --json, marked steady_state = false
        print(f"speed      none: too short for a steady state (its second half holds "
              f"{s['second_half_motor_turns']:.3g} motor turns, fewer than {s['summary_turns']:g})")
    if s["energy"]:
        t = s["energy"]["total"]
        print("energy     " + ", ".join(f"{k} {t[k]:.3g}" for k in t) + " g um^2 s^-2 (summed)")
    b = s["bundle"]
    print(f"bundle     separation {_g(b['separation_helix_radii'])} R, winding "
          f"{_g(b['winding_turns'])} turns, radius x{_g(b['radius_ratio'])}, "
          f"pitch x{_g(b['pitch_ratio'])}")
    print(f"mode       {s['mode']}  ({s['mode_reason']})")
    if "turning_angle_deg" in s:
        ta = s["turning_angle_deg"]
        print(f"turn       {ta['displacement']:.2f} deg (displacement), {ta['axis']:.2f} deg "
              f"(body axis) between {ta['episodes_s'][0]} and {ta['episodes_s'][1]} s")
    for n in s["notes"]:
        print(f"note       {n}")


def _modes(paths: list[str], csv_path: str | None) -> int:
    """Classify each run; runs that cannot be read are listed with their error."""
    from postprocess.summary import summarize
    rows = []
    for p in paths:
        try:
            s = summarize(p)
            rows.append({"run": p, "motor_torque": " ".join(f"{x:+.5g}" for x in s["motor_torque"]),
                         "mode": s["mode"], "speed_um_per_s": f"{s['speed_um_per_s']:+.4g}",
                         "motor_rate_hz": " ".join(f"{x:+.4g}" for x in s["motor_rate_hz"]),
                         "reason": s["mode_reason"]})
        except RunError as exc:
            rows.append({"run": p, "motor_torque": "", "mode": "error", "speed_um_per_s": "",
                         "motor_rate_hz": "", "reason": str(exc)})
    for r in rows:
        print(f"{r['run']}\t{r['motor_torque']}\t{r['mode']}\t{r['speed_um_per_s']}\t"
              f"{r['reason']}")
    if csv_path:
        import csv
        with open(csv_path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
    return 0 if all(r["mode"] != "error" for r in rows) else 2


def _wall(args: argparse.Namespace) -> int:
    """postprocess wall: the near-wall summary as JSON, and the top-view figure."""
    from pathlib import Path

    from postprocess.data import load_run, run_file
    from postprocess import wall
    run = load_run(args.run)
    try:
        z0 = wall.run_wall_height(run.config, args.z0)
    except ValueError as exc:
        raise RunError(str(exc)) from None
    k = run.t >= args.since
    if k.sum() < 3:
        raise RunError(f"--since {args.since}: fewer than 3 frames left")
    s = wall.near_wall_summary(run.t[k], run.C[k], run.R[k][:, :, 2], z0)
    out = Path(args.out) if args.out else run_file(args.run).parent
    out.mkdir(parents=True, exist_ok=True)
    wall.topview_figure(run.t[k], run.C[k], z0).savefig(out / "wall_topview.png", dpi=120)
    print(json.dumps({"z0_um": z0, "since_s": args.since, **s,
                      "figure": str(out / "wall_topview.png")}, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m postprocess",
                                 description="Analyse an ibsolver run (directory holding run.h5).")
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("summary", help="steady-state numbers and the detected swimming mode")
    a.add_argument("run")
    a.add_argument("--json", action="store_true", help="print JSON")
    a.add_argument("--turns", type=float, default=SUMMARY_TURNS,
                   help="steady window: last TURNS motor turns (at most the last half)")
    a.add_argument("--since", type=float, default=None, metavar="T",
                   help="summarise only the frames from T s on (with --until: one episode)")
    a.add_argument("--until", type=float, default=None, metavar="T",
                   help="summarise only the frames up to T s (an episode of a protocol run)")
    a.add_argument("--turn", type=float, nargs=4, metavar=("T0", "T1", "T2", "T3"),
                   help="also report the turning angle between episodes [T0,T1] and [T2,T3] s")
    b = sub.add_parser("figures", help="standard plots and a rendered snapshot")
    b.add_argument("run")
    b.add_argument("--out", default=None, help="output directory (default RUN_DIR/figures)")
    b.add_argument("--frame", type=int, default=-1, help="frame of the snapshot")
    b.add_argument("--format", default="png", choices=("png", "pdf", "svg"),
                   help="file format of the plots (default png)")
    b.add_argument("--no-snapshot", action="store_true", help="skip the pyvista snapshot")
    b.add_argument("--movie", type=int, default=0, metavar="N",
                   help="also write movie.gif of N frames (pyvista, off-screen)")
    d = sub.add_parser("sweep", help="speed/rates vs torque fits and the (τ1, τ2) mode map of a sweep")
    d.add_argument("sweep_dir", help="the sweep's output directory (holding case_NNNN/)")
    d.add_argument("--out", default=None, help="where to write sweep_report.json and mode_map.png")
    d.add_argument("--runs", nargs="+", default=(), metavar="RUN_DIR",
                   help="run directories that replace the sweep's runs of the same torques "
                        "(a case rerun or continued outside the sweep)")
    v = sub.add_parser("view", help="3-D view (PNG, and an MP4 with --movie): body, flagella "
                                    "as tubes coloured by torsion, |u| plane co-moving with "
                                    "the cell, streamlines, tracers")
    v.add_argument("run")
    v.add_argument("--out", default=None, help="output directory (default RUN_DIR/view)")
    v.add_argument("--frame", type=int, default=None,
                   help="frame of the PNG (default: the last with a velocity snapshot)")
    from postprocess.view import FLOW, FLOWS
    v.add_argument("--flow", default=FLOW, choices=FLOWS,
                   help="the velocity drawn on the plane: lab-frame u (lab, the default), u - V (the "
                        "frame translating with the cell: swimmer) or u - (V + Omega x (x - C)) "
                        "(seen by the rigid body: body)")
    v.add_argument("--movie", action="store_true", help="also write view.mp4")
    v.add_argument("--frames", type=int, default=60, help="movie frames (spread over the run)")
    v.add_argument("--fps", type=float, default=15.0)
    w = sub.add_parser("wall", help="near-wall observables (height, tilt, sense and radius of "
                                    "the path in the wall plane) and a top-view figure")
    w.add_argument("run")
    w.add_argument("--since", type=float, default=0.0, metavar="T", help="frames from T s on")
    w.add_argument("--z0", type=float, default=None, help="wall height (default: the run's)")
    w.add_argument("--out", default=None, help="where to write wall_topview.png (default RUN_DIR)")
    c = sub.add_parser("modes", help="classify many runs (e.g. a sweep): one line per run")
    c.add_argument("runs", nargs="+", help="run directories (those without run.h5 are skipped)")
    c.add_argument("--csv", default=None, help="also write the table as CSV")
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    try:
        if args.cmd == "summary":
            from postprocess.summary import summarize
            s = summarize(args.run, turns=args.turns, until=args.until, since=args.since)
            if args.turn:
                from postprocess import kinematics as kin
                from postprocess.data import load_run
                run = load_run(args.run)
                t0, t1, t2, t3 = args.turn
                try:
                    s["turning_angle_deg"] = {
                        "episodes_s": [[t0, t1], [t2, t3]],
                        "displacement": kin.turning_angle(run, (t0, t1), (t2, t3)),
                        "axis": kin.turning_angle(run, (t0, t1), (t2, t3), use="axis")}
                except ValueError as exc:
                    raise RunError(f"--turn: {exc}") from None
            if args.json:
                print(json.dumps(s, indent=2))
            else:
                _print_text(s)
        elif args.cmd == "view":
            from postprocess.data import run_file
            from postprocess.view import render_view_movie, render_view_png
            out = args.out or run_file(args.run).parent / "view"
            print(render_view_png(args.run, out, args.frame, flow=args.flow))
            if args.movie:
                print(render_view_movie(args.run, out, args.frames, args.fps, flow=args.flow))
        elif args.cmd == "modes":
            return _modes(args.runs, args.csv)
        elif args.cmd == "wall":
            return _wall(args)
        elif args.cmd == "sweep":
            from postprocess.sweeps import report
            res = report(args.sweep_dir, args.out, tuple(args.runs))
            print(json.dumps({k: v for k, v in res.items() if k != "runs"}, indent=2))
            for r in res["runs"]:
                print(f"{r['dir']}\t{r.get('tau')}\t{r['mode']}\t{r.get('speed_um_per_s')}")
        else:
            from postprocess.figures import write_figures
            written, notes = write_figures(args.run, args.out, snapshot=not args.no_snapshot,
                                           frame=args.frame, movie_frames=args.movie, fmt=args.format)
            for name, p in written.items():
                print(f"{name:12s} {p}")
            for n in notes:
                print(f"note: {n}", file=sys.stderr)
    except RunError as exc:
        print(f"postprocess: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
