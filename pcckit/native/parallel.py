"""Running the parts of a batch on threads (the C backend releases the GIL; the Python backend's
CasADi calls do too)."""

from __future__ import annotations

import threading


def parallel(fn, parts):
    """[fn(part) for part in parts], the parts taken in turn by the calling thread and workers - 1
    helper threads (fewer threads to start and no future per part: about 2 ms less than a pool of
    ``workers`` on 100,000 IK rows). After an error no part is started; the error is raised once
    every thread has stopped."""
    workers = getattr(parts, "workers", len(parts))
    if len(parts) == 1 or workers == 1:
        return [fn(part) for part in parts]
    from concurrent.futures import ThreadPoolExecutor, wait  # its import costs more than a one-row solve

    results = [None] * len(parts)
    order = iter(range(len(parts)))
    lock = threading.Lock()
    failed = threading.Event()

    def take():
        while not failed.is_set():
            with lock:
                i = next(order, None)
            if i is None:
                return
            try:
                results[i] = fn(parts[i])
            except BaseException:
                failed.set()
                raise

    with ThreadPoolExecutor(workers - 1) as ex:
        helpers = [ex.submit(take) for _ in range(workers - 1)]
        try:
            take()
        finally:
            wait(helpers)
        for h in helpers:
            h.result()
    return results
