#!/usr/bin/python3
"""A bounded soak of flatvpr-server on loopback (run by ./scripts/soak).

Starts the server on a free 127.0.0.1 port with a temporary database, stores a
small synthetic world (flatvpr-sim) and one map, then runs several client
processes for --duration-s seconds, each a fixed random mix of operations:

    query      QueryPlace, one raw descriptor, k = 5, dense        70 %
    localize   a Localize stream of 30 frames (odometry + descriptor) 10 %
    upload     a 100-frame session (kept for a later build/delete)  8 %
    build      a map of an uploaded session with the stored adapter  5 %
    delete     the oldest own map, else the oldest own session       5 %
    list       ListMaps                                               2 %

Every call has a deadline. The server's RSS is read from /proc every 30 s.
Prints, and writes as JSON (--out): operations per second, p50/p99 latency per
operation, errors by gRPC code, the RSS series and its growth after warm-up.
Fails (exit 1) when a call ends with a code no client should see (INTERNAL,
UNKNOWN, DATA_LOSS, UNAVAILABLE while the server is up), when the server dies
or does not stop cleanly, or when RSS grows after warm-up by more than
--rss-growth-mib.
"""
import argparse
import json
import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time

OPERATIONS = [("query", 70), ("localize", 10), ("upload", 8), ("build", 5), ("delete", 5),
              ("list", 2)]
# Codes a correct server may answer under this load (a busy job queue, an
# object still in use or already deleted by the race of two operations).
EXPECTED = {"OK", "RESOURCE_EXHAUSTED", "FAILED_PRECONDITION", "NOT_FOUND", "DEADLINE_EXCEEDED"}


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def rss_kib(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def percentile(values, q):
    if not values:
        return float("nan")
    ordered = sorted(values)
    return ordered[min(len(ordered) - 1, int(q * len(ordered)))]


def read_session(folder):
    import numpy as np
    poses = np.loadtxt(os.path.join(folder, "poses.csv"), delimiter=",", skiprows=1)
    descriptors = np.load(os.path.join(folder, "descriptors.npy")).astype("<f4")
    odometry = np.loadtxt(os.path.join(folder, "odometry.csv"), delimiter=",", skiprows=1)
    return poses, descriptors, odometry


def upload_requests(pb, name, poses, descriptors, chunk=200):
    header = pb["sessions"].SessionHeader(name=name, season="soak",
                                          descriptor_dim=descriptors.shape[1])
    yield pb["sessions"].UploadSessionRequest(header=header)
    for begin in range(0, len(poses), chunk):
        frames = []
        for i in range(begin, min(len(poses), begin + chunk)):
            t, x, y, theta = poses[i]
            frames.append(pb["sessions"].Frame(
                timestamp_s=float(t), pose=pb["common"].Pose2(x_m=x, y_m=y, theta_rad=theta),
                descriptor_f32=descriptors[i].tobytes()))
        yield pb["sessions"].UploadSessionRequest(chunk=pb["sessions"].FrameChunk(frames=frames))


def load_stubs(stubs):
    sys.path.insert(0, stubs)
    import grpc  # noqa: F401
    from flatvpr.v1 import (common_pb2, localization_pb2, localization_pb2_grpc, maps_pb2,
                            maps_pb2_grpc, queries_pb2, queries_pb2_grpc, sessions_pb2,
                            sessions_pb2_grpc, jobs_pb2, jobs_pb2_grpc, adapters_pb2)
    return {"common": common_pb2, "sessions": sessions_pb2, "sessions_grpc": sessions_pb2_grpc,
            "maps": maps_pb2, "maps_grpc": maps_pb2_grpc, "queries": queries_pb2,
            "queries_grpc": queries_pb2_grpc, "loc": localization_pb2,
            "loc_grpc": localization_pb2_grpc, "jobs": jobs_pb2, "jobs_grpc": jobs_pb2_grpc,
            "adapters": adapters_pb2}


def worker(args):
    """One client process: the operation mix until the deadline; JSON lines out."""
    import grpc
    pb = load_stubs(args.stubs)
    poses, descriptors, odometry = read_session(args.session_dir)
    channel = grpc.insecure_channel(args.target)
    sessions = pb["sessions_grpc"].SessionServiceStub(channel)
    maps = pb["maps_grpc"].MapServiceStub(channel)
    queries = pb["queries_grpc"].QueryServiceStub(channel)
    loc = pb["loc_grpc"].LocalizationServiceStub(channel)
    rng = random.Random(args.seed)
    names, weights = zip(*OPERATIONS)
    own_sessions, own_maps = [], []
    out = open(args.out, "w")
    deadline = time.time() + args.duration_s
    n = 0
    while time.time() < deadline:
        op = rng.choices(names, weights)[0]
        code = "OK"
        start = time.perf_counter()
        try:
            if op == "query":
                i = rng.randrange(len(descriptors))
                queries.QueryPlace(pb["queries"].QueryPlaceRequest(
                    map_id=args.map_id, k=5, descriptors_f32=descriptors[i].tobytes()), timeout=10)
            elif op == "localize":
                first = rng.randrange(len(descriptors) - 30)

                def messages():
                    yield pb["loc"].LocalizeRequest(start=pb["loc"].LocalizeStart(
                        map_id=args.map_id, num_particles=1000, seed=n + 1))
                    for i in range(first, first + 30):
                        if i > first:
                            _, dx, dy, dth = odometry[i]
                            yield pb["loc"].LocalizeRequest(
                                odometry=pb["common"].Pose2(x_m=dx, y_m=dy, theta_rad=dth))
                        yield pb["loc"].LocalizeRequest(descriptor_f32=descriptors[i].tobytes())
                answers = sum(1 for _ in loc.Localize(messages(), timeout=20))
                if answers != 60:
                    code = "WRONG_ANSWER_COUNT"
            elif op == "upload":
                begin = rng.randrange(len(poses) - 100)
                reply = sessions.UploadSession(upload_requests(
                    pb, f"soak-{args.seed}-{n}", poses[begin:begin + 100],
                    descriptors[begin:begin + 100]), timeout=30)
                own_sessions.append(reply.session_id)
            elif op == "build":
                if own_sessions:
                    reply = maps.BuildMap(pb["maps"].BuildMapRequest(
                        session_id=own_sessions[-1], adapter_id=args.adapter_id,
                        anchor_spacing_m=20.0), timeout=10)
                    own_maps.append(reply.map_id)
                else:
                    op = "build(skipped)"
            elif op == "delete":
                if own_maps:
                    maps.DeleteMap(pb["maps"].DeleteMapRequest(map_id=own_maps[0]), timeout=10)
                    own_maps.pop(0)
                elif own_sessions:
                    sessions.DeleteSession(pb["sessions"].DeleteSessionRequest(
                        session_id=own_sessions[0]), timeout=10)
                    own_sessions.pop(0)
                else:
                    op = "delete(skipped)"
            else:
                maps.ListMaps(pb["maps"].ListMapsRequest(), timeout=10)
        except grpc.RpcError as error:
            code = error.code().name
            if op == "delete" and code == "FAILED_PRECONDITION" and own_maps:
                own_maps.pop(0)  # still building: forget it, delete something else later
        ms = 1e3 * (time.perf_counter() - start)
        out.write(json.dumps({"t": time.time(), "op": op, "code": code, "ms": ms}) + "\n")
        n += 1
    out.close()
    return 0


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--server-bin", required=True)
    parser.add_argument("--sim-bin", required=True)
    parser.add_argument("--cli-bin", required=True)
    parser.add_argument("--stubs", required=True)
    parser.add_argument("--duration-s", type=float, default=600.0)
    parser.add_argument("--clients", type=int, default=4)
    parser.add_argument("--warmup-s", type=float, default=60.0)
    parser.add_argument("--rss-growth-mib", type=float, default=64.0)
    parser.add_argument("--out", default="")
    # Worker mode (internal).
    parser.add_argument("--worker", action="store_true")
    parser.add_argument("--target", default="")
    parser.add_argument("--session-dir", default="")
    parser.add_argument("--map-id", type=int, default=0)
    parser.add_argument("--adapter-id", type=int, default=0)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    if args.worker:
        return worker(args)
    if not (1 <= args.clients <= 16) or not (10 <= args.duration_s <= 3600):
        sys.exit("soak: --clients in [1, 16] and --duration-s in [10, 3600]")

    with tempfile.TemporaryDirectory(prefix="flatvpr_soak_") as tmp:
        world = os.path.join(tmp, "world")
        subprocess.run([args.sim_bin, "--out", world, "--length-m", "1500", "--sessions", "3",
                        "--dim", "64", "--seed", "7"], check=True, timeout=120,
                       stdout=subprocess.DEVNULL)
        session_dirs = sorted(os.path.join(world, d) for d in os.listdir(world)
                              if os.path.isdir(os.path.join(world, d)))
        port = free_port()
        target = f"127.0.0.1:{port}"
        log = open(os.path.join(tmp, "server.log"), "w")
        server = subprocess.Popen([args.server_bin, "--listen", target, "--db",
                                   os.path.join(tmp, "soak.db"), "--log-level", "warn",
                                   "--job-queue", "4"], stdout=log, stderr=log)
        cli = [args.cli_bin, "--server", target, "--quiet", "--json"]
        try:
            for _ in range(200):
                if subprocess.run(cli + ["health"], capture_output=True).returncode == 0:
                    break
                time.sleep(0.1)
            subprocess.run(cli + ["upload", "--world", world], check=True, capture_output=True,
                           timeout=120)
            built = subprocess.run(cli + ["build", "--session", "1", "--epochs", "5",
                                          "--hidden-dim", "32", "--seed", "1"],
                                   check=True, capture_output=True, text=True, timeout=300)
            maps = json.loads(subprocess.run(cli + ["maps"], check=True, capture_output=True,
                                             text=True).stdout)
            map_id = int(maps[0]["map_id"])
            adapter_id = int(maps[0]["adapter_id"])
            print(f"soak: server pid {server.pid} on {target}; map {map_id}, adapter {adapter_id};"
                  f" {args.clients} clients for {args.duration_s:.0f} s", flush=True)
            del built

            workers = []
            for c in range(args.clients):
                out = os.path.join(tmp, f"worker{c}.jsonl")
                workers.append((out, subprocess.Popen(
                    [sys.executable, __file__, "--worker", "--server-bin", args.server_bin,
                     "--sim-bin", args.sim_bin, "--cli-bin", args.cli_bin, "--stubs", args.stubs,
                     "--target", target, "--session-dir", session_dirs[1 + c % 2],
                     "--map-id", str(map_id), "--adapter-id", str(adapter_id),
                     "--seed", str(c + 1), "--duration-s", str(args.duration_s),
                     "--out", out])))
            began = time.time()
            rss = [(0.0, rss_kib(server.pid))]
            while any(p.poll() is None for _, p in workers):
                time.sleep(1.0)
                now = time.time() - began
                if now - rss[-1][0] >= 30.0:
                    rss.append((now, rss_kib(server.pid)))
                    print(f"soak: t={now:5.0f} s  server RSS {rss[-1][1] / 1024:7.1f} MiB",
                          flush=True)
                if server.poll() is not None:
                    break
                if now > args.duration_s + 120:
                    for _, p in workers:
                        p.kill()
            rss.append((time.time() - began, rss_kib(server.pid) if server.poll() is None else 0))
            alive = server.poll() is None
            records = []
            for out, p in workers:
                p.wait()
                with open(out) as f:
                    records.extend(json.loads(line) for line in f)
        finally:
            server.send_signal(signal.SIGTERM)
            try:
                server.wait(timeout=30)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
            log.close()
        stopped_cleanly = server.returncode == 0

        elapsed = max(r["t"] for r in records) - min(r["t"] for r in records) if records else 0
        summary = {"duration_s": elapsed, "clients": args.clients, "operations": {},
                   "codes": {}, "rss_kib": rss, "server_alive_at_end": alive,
                   "server_stopped_cleanly": stopped_cleanly}
        for op, _ in OPERATIONS:
            mine = [r for r in records if r["op"] == op]
            ok = [r["ms"] for r in mine if r["code"] == "OK"]
            summary["operations"][op] = {
                "count": len(mine), "per_s": len(mine) / elapsed if elapsed else 0,
                "ok": len(ok), "p50_ms": percentile(ok, 0.50), "p99_ms": percentile(ok, 0.99)}
        for r in records:
            key = f'{r["op"]}:{r["code"]}'
            summary["codes"][key] = summary["codes"].get(key, 0) + 1
        after_warmup = [k for t, k in rss if t >= args.warmup_s]
        growth_mib = (max(after_warmup) - after_warmup[0]) / 1024 if len(after_warmup) > 1 else 0
        summary["rss_growth_after_warmup_mib"] = growth_mib
        unexpected = {k: v for k, v in summary["codes"].items()
                      if k.split(":")[1] not in EXPECTED}
        summary["unexpected_codes"] = unexpected

        print(f"\nsoak: {len(records)} operations in {elapsed:.0f} s "
              f"({len(records) / elapsed if elapsed else 0:.1f}/s), {args.clients} clients")
        print(f"{'operation':<10} {'count':>7} {'per s':>8} {'ok':>7} {'p50 ms':>8} {'p99 ms':>8}")
        for op, s in summary["operations"].items():
            print(f"{op:<10} {s['count']:>7} {s['per_s']:>8.1f} {s['ok']:>7} "
                  f"{s['p50_ms']:>8.2f} {s['p99_ms']:>8.2f}")
        print("codes:", ", ".join(f"{k}={v}" for k, v in sorted(summary["codes"].items())))
        print("RSS (MiB):", " ".join(f"{t:.0f}s:{k / 1024:.1f}" for t, k in rss))
        print(f"RSS growth after {args.warmup_s:.0f} s warm-up: {growth_mib:.1f} MiB "
              f"(bound {args.rss_growth_mib:.0f} MiB)")
        if args.out:
            with open(args.out, "w") as f:
                json.dump(summary, f, indent=2)
        failures = []
        if unexpected:
            failures.append(f"unexpected codes {unexpected}")
        if not alive:
            failures.append("the server died: " + open(log.name).read()[-2000:])
        if not stopped_cleanly:
            failures.append(f"the server exited with {server.returncode} on SIGTERM")
        if growth_mib > args.rss_growth_mib:
            failures.append(f"RSS grew {growth_mib:.1f} MiB after warm-up")
        for failure in failures:
            print("soak: FAIL:", failure, file=sys.stderr)
        return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
