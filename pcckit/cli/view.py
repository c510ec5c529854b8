"""pcckit view: the live 3D view in the browser, with a 6-DOF target interactor, a scenario's path or a recorded run."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from pcckit.cli.common import UsageError, c_library, model_of
from pcckit.sim.control import CONTROLLERS
from pcckit.sim.simulate import SCENARIOS


def add_arguments(p) -> None:
    p.add_argument("--model", metavar="FILE", help="robot model file or shipped model name (default: hku-triple)")
    p.add_argument("--controller", choices=CONTROLLERS + ("none",), default="qp")
    p.add_argument("--estimator", choices=("fk", "ekf", "rod"), default="fk",
                   help="the estimated shape: FK of the IMUs' attitudes, or the iterated EKF of the raw IMUs and "
                        "the encoders, drawn with the tip's 95 %% covariance ellipsoid; rod: the rod-model estimator "
                        "(a rod plant), its tip with its ellipsoid and its tip force as an arrow")
    p.add_argument("--plant", choices=("pcc", "disks", "cosserat"), default="pcc", help="the simulated robot")
    p.add_argument("--load", choices=("steps", "sine", "steps+sine"),
                   help="a time-varying external tip force on the rod plant, drawn as an arrow")
    p.add_argument("--scenario", choices=SCENARIOS, help="play a Fig. 8 or Fig. 9 path as the moving target")
    p.add_argument("--speed", type=float, metavar="W", help="circle3d angular speed in rad/s")
    p.add_argument("--replay", metavar="RUN.mcap", help="play a recorded run (simulate --record) with a time slider")
    p.add_argument("--host", default="127.0.0.1", help="address to serve on (default: this machine only)")
    p.add_argument("--port", type=int, default=8080)
    p.add_argument("--port-retries", type=int, default=0, metavar="N",
                   help="if --port is busy, try the next N ports (default 0: exit instead)")
    p.add_argument("--allow-remote", action="store_true",
                   help="let a --host that other machines reach be served; the URL then carries a token")
    p.add_argument("--record-dir", metavar="DIR", default=".",
                   help="where the record button writes its MCAP files (default: the working directory)")
    p.set_defaults(func=run)


def run(args) -> int:
    from pcckit.sim.simulate import SCENARIOS
    from pcckit.viz.view import Viewer

    model = model_of(args)
    if not 0 < args.port < 65536:
        raise UsageError(f"--port must be in 1..65535, got {args.port}")
    if args.replay and not Path(args.replay).is_file():
        raise UsageError(f"--replay: {args.replay}: no such file")
    if args.scenario and args.scenario not in SCENARIOS:
        raise UsageError(f"unknown scenario '{args.scenario}'")
    if args.speed is not None and not (math.isfinite(args.speed) and 0 < args.speed <= 20):
        raise UsageError(f"--speed must be a positive number of rad/s up to 20, got {args.speed}")
    c_library(model)
    try:
        viewer = Viewer(model, args.controller, args.scenario, args.speed, args.replay, args.host, args.port,
                        allow_remote=args.allow_remote, port_retries=args.port_retries, record_dir=args.record_dir,
                        estimator=args.estimator, plant=args.plant, load=args.load)
        url = viewer.start()
    except ValueError as exc:  # ServeError included
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"cannot serve on {args.host}:{args.port}: {exc.strerror or exc}") from None
    if viewer.listener.token is not None:
        print(f"pcckit view: serving other machines on {args.host}, port {viewer.listener.port}: anyone with the "
              "URL (token included) can drive the simulation and record into --record-dir; the traffic is "
              "not encrypted", file=sys.stderr)
    print(f"pcckit view: {url}  (Ctrl+C stops)", flush=True)
    try:
        while True:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
    print("pcckit view: stopped", file=sys.stderr)
    return 0
