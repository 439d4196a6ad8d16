"""Takeover: two fleet monitors share N rovers through a router; one is killed.

A router (``rover-hil router``), two ``monitor --from zenoh --fleet-member`` processes (north
and south, clients of the router) and a publisher of N rovers' downlink batches in real time
(rendered beforehand by the fleet emulator core, 8 distinct rovers replicated to N with their
own ids, as ``bench_fleet.py`` does). One template rover gets a Model B 30 % short on wheel 1
at ``--short-at`` s. At ``--kill-at`` s south is killed (SIGKILL); every rover's
``rover/<id>/state`` is polled until north answers for all of them. Reported: how long after
the kill every rover was watched again (wall clock; the state's ``watched_since_t``, the
rovers' own time, is printed beside it), and whether north confirmed the short on a rover
that south had watched.

    python benchmarks/bench_takeover.py --rovers 100
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rovers", type=int, default=100)
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--kill-at", type=float, default=6.0)
    parser.add_argument("--short-at", type=float, default=13.0)
    args = parser.parse_args(argv)
    import multiprocessing as mp

    import zenoh

    sys.path.insert(0, str(Path(__file__).parent))
    from bench_fleet import TEMPLATES, free_port, publish, render, wait_listening

    from ground_station.fleet_core import owner_of
    from protocols.alerts import AlertKind, AlertState, from_json
    from protocols.fleet_net import FleetNet, open_fleet_session

    rovers = [f"bench{r + 1}" for r in range(args.rovers)]
    owners = {r: owner_of(r, ["north", "south"]) for r in rovers}
    # a template whose rovers include some of south's: the short is looked for on those
    template = next(k for k in range(TEMPLATES)
                    if any(owners[r] == "south" for r in rovers[k::TEMPLATES]))
    victims = [r for r in rovers[template::TEMPLATES] if owners[r] == "south"]
    t = time.perf_counter()
    slots = render(args.seconds, template, args.short_at)
    print(f"rendered {TEMPLATES} rovers x {args.seconds:g} s in {time.perf_counter() - t:.1f} s; "
          f"{sum(o == 'south' for o in owners.values())} of {args.rovers} rovers are south's; "
          f"short on {len(victims)} of them", flush=True)
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    tmp = Path(tempfile.mkdtemp(prefix="bench_takeover_"))
    procs = [subprocess.Popen([sys.executable, "-m", "rover_hil", "router", "--zenoh-listen",
                               ep, "--quiet"], stderr=subprocess.PIPE, text=True)]
    wait_listening(port, procs[0])
    files = {m: tmp / f"{m}.jsonl" for m in ("north", "south")}
    mons = {m: subprocess.Popen([sys.executable, "-m", "rover_hil", "monitor", "--from", "zenoh",
                                 "--zenoh-mode", "client", "--zenoh-connect", ep,
                                 "--fleet-member", m, "--mavlink", "none", "--alerts",
                                 str(files[m]), "--quiet"], stderr=subprocess.PIPE, text=True)
            for m in ("north", "south")}
    procs += list(mons.values())
    session = None
    try:
        time.sleep(4.0)  # the monitors load their kernels and join
        sent = mp.Value("q", 0)
        start_wall = time.time() + 1.0
        pub = mp.get_context("fork").Process(target=publish,
                                             args=(port, args.rovers, slots, start_wall, sent))
        pub.start()
        # (opened after the fork: a forked zenoh session hangs the child)
        session = open_fleet_session(FleetNet(mode="client", connect=(ep,)), "bench")

        def watched() -> dict[str, tuple[str, float]]:
            out = {}
            for reply in session.get("rover/*/state", timeout=1.0,
                                     target=zenoh.QueryTarget.ALL):
                if reply.ok is not None:
                    body = json.loads(reply.ok.payload.to_string())
                    out[body["rover"]] = (body["member"], body["watched_since_t"])
            return out

        while time.time() < start_wall + args.kill_at:
            time.sleep(0.05)
        before = watched()
        shared = sum(1 for r in rovers if before.get(r, ("",))[0] == owners[r])
        t_kill = time.time()
        mons["south"].send_signal(signal.SIGKILL)
        mons["south"].communicate(timeout=10)
        all_back = None
        since_max = None
        while time.time() < t_kill + 15.0:
            now = watched()
            if all(now.get(r, ("",))[0] == "north" for r in rovers):
                all_back = time.time() - t_kill
                since_max = max(now[r][1] for r in rovers if owners[r] == "south") - t_kill
                break
            time.sleep(0.1)
        pub.join(args.seconds + 60)
        time.sleep(2.0)
        records = [from_json(line) for line in files["north"].read_text().splitlines()
                   if line.strip()] if files["north"].exists() else []
        confirmed = sorted({r.rover for r in records if r.rover in victims
                            and r.kind is AlertKind.SHORT_CIRCUIT
                            and r.state is AlertState.CONFIRMED})
        print(f"before the kill: {shared} of {args.rovers} rovers watched by their owner")
        print("every rover watched again by north: "
              + ("never (15 s)" if all_back is None else
                 f"{all_back:.2f} s after the kill (newest watched_since_t of south's rovers "
                 f"{since_max:+.2f} s from it)"))
        print(f"short confirmed by north on {len(confirmed)} of the {len(victims)} rovers of "
              f"south that carry it: {', '.join(confirmed) or '-'}")
    finally:
        if session is not None:
            session.close()
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.communicate(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
    return 0


if __name__ == "__main__":
    sys.exit(main())
