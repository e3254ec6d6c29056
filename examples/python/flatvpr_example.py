#!/usr/bin/env python3
"""A minimal Python client of flatvpr-server: upload a session, build a map,
query a place.

Robot stacks are often Python; this shows the whole API round trip with
Debian's python3-grpcio and the stubs the build generates from
proto/flatvpr/v1/*.proto (into <build>/python).

    python3 examples/python/flatvpr_example.py \
        --stubs build/python --server 127.0.0.1:50051 \
        [--session-dir world/2012-01-08] [--epochs 3] [--tls-ca ca.pem] [--api-key KEY]

--tls-ca opens a TLS channel trusting that CA; --api-key (or FLATVPR_API_KEY)
is sent as "authorization: Bearer <key>" with every call. --stubs may instead be given as the environment variable FLATVPR_PYTHON_STUBS.
Without --session-dir a small synthetic session (a 300 m straight route with
smoothly varying descriptors) is made up with numpy.

Descriptors travel as little-endian float32 bytes (see common.proto), so a
numpy array is sent with `array.astype('<f4').tobytes()`.
"""
import argparse
import csv
import os
import sys

import numpy as np


def load_stubs(stubs_dir):
    if not stubs_dir:
        sys.exit("flatvpr_example: give --stubs DIR or set FLATVPR_PYTHON_STUBS")
    sys.path.insert(0, stubs_dir)
    global grpc, sessions_pb2, sessions_pb2_grpc, maps_pb2, maps_pb2_grpc
    global jobs_pb2, jobs_pb2_grpc, queries_pb2, queries_pb2_grpc, common_pb2, adapters_pb2
    import grpc
    from flatvpr.v1 import (adapters_pb2, common_pb2, jobs_pb2, jobs_pb2_grpc, maps_pb2,
                            maps_pb2_grpc, queries_pb2, queries_pb2_grpc, sessions_pb2,
                            sessions_pb2_grpc)


def read_session_folder(path):
    """poses.csv (timestamp,x,y,theta) + descriptors.npy (N x D float32)."""
    with open(os.path.join(path, "poses.csv"), newline="") as f:
        rows = list(csv.reader(f))
    if rows[0] != ["timestamp", "x", "y", "theta"]:
        sys.exit(f"flatvpr_example: unexpected header in {path}/poses.csv: {rows[0]}")
    poses = np.array([[float(v) for v in row] for row in rows[1:] if row], dtype=np.float64)
    descriptors = np.load(os.path.join(path, "descriptors.npy")).astype(np.float32)
    if len(poses) != len(descriptors):
        sys.exit("flatvpr_example: poses.csv and descriptors.npy differ in rows")
    return os.path.basename(os.path.normpath(path)), poses, descriptors


def synthetic_session(frames=300, dim=32, seed=3):
    """A straight route, one frame per metre; descriptors drift smoothly."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames, dtype=np.float64)
    poses = np.stack([t, t, np.zeros(frames), np.zeros(frames)], axis=1)  # timestamp,x,y,theta
    directions = rng.standard_normal((frames // 50 + 2, dim))
    s = t / 50.0
    i = np.floor(s).astype(int)
    w = (s - i)[:, None]
    descriptors = (1 - w) * directions[i] + w * directions[i + 1]
    descriptors += 0.05 * rng.standard_normal((frames, dim))
    descriptors /= np.linalg.norm(descriptors, axis=1, keepdims=True)
    return "synthetic", poses, descriptors.astype(np.float32)


def upload_requests(name, poses, descriptors, chunk_frames=500):
    """The UploadSession stream: a header, then chunks of frames in order."""
    yield sessions_pb2.UploadSessionRequest(header=sessions_pb2.SessionHeader(
        name=name, season="example", descriptor_dim=descriptors.shape[1],
        num_frames=len(poses)))
    for begin in range(0, len(poses), chunk_frames):
        chunk = sessions_pb2.FrameChunk()
        for (timestamp, x, y, theta), descriptor in zip(poses[begin:begin + chunk_frames],
                                                        descriptors[begin:begin + chunk_frames]):
            chunk.frames.add(timestamp_s=timestamp,
                             pose=common_pb2.Pose2(x_m=x, y_m=y, theta_rad=theta),
                             descriptor_f32=descriptor.astype("<f4").tobytes())
        yield sessions_pb2.UploadSessionRequest(chunk=chunk)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--server", default="127.0.0.1:50051")
    parser.add_argument("--api-key", default=os.environ.get("FLATVPR_API_KEY", ""),
                        help="API key (default: $FLATVPR_API_KEY)")
    parser.add_argument("--tls-ca", default="",
                        help="PEM CA of the server's certificate (default: plaintext)")
    parser.add_argument("--stubs", default=os.environ.get("FLATVPR_PYTHON_STUBS", ""))
    parser.add_argument("--session-dir", default="")
    parser.add_argument("--epochs", type=int, default=3)
    parser.add_argument("--hidden-dim", type=int, default=32)
    parser.add_argument("--query-frame", type=int, default=-1,
                        help="frame whose descriptor is queried (default: the middle one)")
    args = parser.parse_args()
    load_stubs(args.stubs)

    if args.session_dir:
        name, poses, descriptors = read_session_folder(args.session_dir)
    else:
        name, poses, descriptors = synthetic_session()

    if args.tls_ca:
        with open(args.tls_ca, "rb") as f:
            channel = grpc.secure_channel(args.server, grpc.ssl_channel_credentials(f.read()))
    else:
        channel = grpc.insecure_channel(args.server)
    # Sent with every call when the server has API keys.
    auth = [("authorization", f"Bearer {args.api_key}")] if args.api_key else None
    try:
        grpc.channel_ready_future(channel).result(timeout=5)
    except grpc.FutureTimeoutError:
        sys.exit(f"flatvpr_example: cannot reach flatvpr-server at {args.server}")
    sessions = sessions_pb2_grpc.SessionServiceStub(channel)
    maps = maps_pb2_grpc.MapServiceStub(channel)
    jobs = jobs_pb2_grpc.JobServiceStub(channel)
    queries = queries_pb2_grpc.QueryServiceStub(channel)

    try:
        # 1. Upload (client streaming; committed atomically when the stream closes).
        uploaded = sessions.UploadSession(upload_requests(name, poses, descriptors), timeout=60,
                                         metadata=auth)
        print(f"uploaded session {uploaded.session_id} '{name}': {uploaded.num_frames} frames")

        # 2. Build a map, training its adapter on the same session first.
        training = adapters_pb2.TrainingParameters(
            epochs=args.epochs, adapter=adapters_pb2.AdapterConfig(hidden_dim=args.hidden_dim))
        started = maps.BuildMap(maps_pb2.BuildMapRequest(
            session_id=uploaded.session_id, train=training, anchor_spacing_m=100.0), timeout=30,
            metadata=auth)
        last = None
        for progress in jobs.WatchJob(jobs_pb2.WatchJobRequest(job_id=started.job_id),
                                     metadata=auth):
            last = progress
            print(f"  job {progress.job_id}: {progress.stage} "
                  f"epoch {progress.epoch}/{progress.epochs}")
        if last is None or last.state != jobs_pb2.JOB_STATE_SUCCEEDED:
            sys.exit(f"flatvpr_example: build failed: {last.message if last else 'no progress'}")
        map_id = started.map_id or last.result_id  # a succeeded build's result is its map
        print(f"map {map_id} ready")

        # 3. Query the place of one frame's raw descriptor.
        frame = args.query_frame if args.query_frame >= 0 else len(poses) // 2
        answer = queries.QueryPlace(queries_pb2.QueryPlaceRequest(
            map_id=map_id, k=3, mode=common_pb2.SEARCH_MODE_DENSE,
            descriptors_f32=descriptors[frame].astype("<f4").tobytes()), timeout=10,
            metadata=auth)
        true_x, true_y = poses[frame][1], poses[frame][2]
        for rank, place in enumerate(answer.results[0].places, start=1):
            error_m = float(np.hypot(place.pose.x_m - true_x, place.pose.y_m - true_y))
            print(f"top place {rank}: x={place.pose.x_m:.1f} m y={place.pose.y_m:.1f} m "
                  f"arc={place.arc_length_m:.1f} m  ({error_m:.1f} m from frame {frame})")
    except grpc.RpcError as error:
        sys.exit(f"flatvpr_example: {error.code().name}: {error.details()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
