"""Many claims-map searches at once on a Dask cluster (scripts/claims_map.py): each
search (scripts/claims_search.py) is a generator that yields the runs it needs; this
runs them through the campaign engine's worker task, ``hil.campaign.engine.run_batch``,
and sends the rows back."""
from __future__ import annotations

from claims_search import BENCH


class Driver:
    """Many searches at once on a Dask client.  ``jobs``: (key, after, start) in a
    dependency order, ``after`` the key whose result the job waits for (or None) and
    ``start(result of after or None)`` the job's search generator.  Each search's request
    is cut into tasks of at most ``batch`` runs (``hil.campaign.engine.run_batch``); a
    search resumes when all of its request's rows are back; ``done(key, result)`` is
    called as each finishes.  ``cached``: results already on disk (not run again)."""

    def __init__(self, client, workers: int, batch: int = 8, active: int | None = None):
        self.client, self.batch = client, batch
        self.active = active or 8 * workers

    def run(self, jobs, cached: dict, done) -> None:
        from distributed import as_completed
        from hil.campaign import engine
        results = dict(cached)
        waiting = [(k, after, start) for k, after, start in jobs if k not in results]
        live: dict = {}                    # key -> [generator, rows, tasks left]
        futures: dict = {}
        ac = as_completed()

        def send(key, gen, rows):
            while True:
                try:
                    req = gen.send(rows) if rows is not None else next(gen)
                except StopIteration as stop:
                    live.pop(key, None)
                    results[key] = stop.value
                    done(key, stop.value)
                    return
                if req:
                    break
                rows = []                  # nothing to run (all cached): answer at once
            chunks = [req[i:i + self.batch] for i in range(0, len(req), self.batch)]
            live[key] = [gen, [None] * len(req), len(chunks)]
            for j, ch in enumerate(chunks):
                work = tuple((j * self.batch + i, tuple(ov)) for i, ov in enumerate(ch))
                f = self.client.submit(engine.run_batch, BENCH, work, pure=False)
                futures[f] = (key, [i for i, _ov in work])
                ac.add(f)

        def refill():
            started = True
            while started and len(live) < self.active:
                started = False           # a search that ends at once can free others
                for i, (key, after, start) in enumerate(waiting):
                    if after is None or after in results:
                        waiting.pop(i)
                        send(key, start(results.get(after)), None)
                        started = True
                        break

        refill()
        while futures or waiting:
            if not futures:
                raise RuntimeError(f"{len(waiting)} searches wait for results that never come "
                                   f"(first: {waiting[0][0]} after {waiting[0][1]})")
            f = next(ac)
            key, indices = futures.pop(f)
            gen, rows, left = live[key]
            if f.status == "finished":
                res = f.result()
            else:                          # a lost batch: every run in it says so
                res = [dict(engine.lost_row("batch lost: " + engine.one_line(f.exception())),
                            index=i) for i in indices]
            for r in res:
                rows[r["index"]] = r
            live[key][2] = left - 1
            if left - 1 == 0:
                send(key, gen, rows)
            refill()
