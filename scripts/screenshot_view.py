#!/usr/bin/env python3
"""The README's screenshot of `pcckit view`: the shipped robot tracking a reachable 6-DOF target,
in headless chromium (SwiftShader WebGL), after the simulated robot has settled on it.

    python scripts/screenshot_view.py [--out docs/view.png]

Exits 1 when the drawn tips do not reach the target (the picture would show a wrong state).
"""

from __future__ import annotations

import argparse
import socket
import sys
import time
from pathlib import Path

import numpy as np

from pcckit.geometry import to_bending
from pcckit.viz.view import Viewer
from pcckit.model import load_model
from pcckit.symbolic import model_functions

# a bend of every section, as (alpha, beta) per section: its tip pose is the target
SECTIONS = [[0.45, 0.6], [0.55, 2.2], [0.35, -1.2]]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("docs/view.png"))
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    model = load_model()
    p, R = (np.asarray(x, float) for x in model_functions(model).tip_pose(to_bending(SECTIONS)))
    p = p.ravel()
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    viewer = Viewer(model, "qp", port=port)
    url = viewer.start()
    try:
        with sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path="/usr/bin/chromium",
                                         args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"])
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(url)
            page.wait_for_selector("canvas", timeout=60000)
            time.sleep(2)
            viewer.set_target(p, R)
            t0 = time.time()
            while time.time() - t0 < 20 and viewer.state()["tip_error_true"] > 5e-4:
                time.sleep(0.2)
            time.sleep(1.5)  # a few scene updates after settling
            # the browser's note that WebGL runs in software is not part of the view
            page.evaluate("""() => { for (const el of document.querySelectorAll('div')) {
                if (el.textContent.startsWith('Software WebGL rendering') && el.querySelector('button')) {
                    el.querySelector('button').click(); } } }""")
            time.sleep(1)
            state = viewer.state()
            args.out.parent.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(args.out))
            browser.close()
    finally:
        viewer.stop()
    err = {k: float(np.linalg.norm(v - p)) for k, v in state["tips"].items()}
    print(f"{args.out}: drawn tips from the target (m): " + ", ".join(f"{k} {v:.2e}" for k, v in err.items()))
    if not state["ik"]["converged"] or err["desired"] > 1e-6 or err["true"] > 2e-3:
        print("screenshot_view: the drawn state does not show the target reached", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
