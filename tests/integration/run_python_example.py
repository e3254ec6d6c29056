#!/usr/bin/env python3
"""Runs examples/python/flatvpr_example.py against a real flatvpr-server.

Starts the server on a free loopback port with a temporary database, TLS (a
CA and certificate made by openssl) and one API key, checks that the example
without the key is refused (UNAUTHENTICATED), writes a
small world with flatvpr-sim (a 600 m route, 1 session, D = 32, seed 7), runs the
example on its session, checks that it uploaded, built and queried, and always
stops the server. Every wait is bounded.
"""
import argparse
import os
import re
import socket
import hashlib
import json
import subprocess
import sys
import tempfile
import time


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for_port(port, process, timeout_s=20.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            return False
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.05)
    return False


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--server-bin", required=True)
    parser.add_argument("--sim-bin", required=True)
    parser.add_argument("--example", required=True)
    parser.add_argument("--stubs", required=True)
    args = parser.parse_args()

    with tempfile.TemporaryDirectory(prefix="flatvpr_py_") as tmp:
        world = os.path.join(tmp, "world")
        subprocess.run([args.sim_bin, "--out", world, "--length-m", "600", "--sessions", "1",
                        "--dim", "32", "--seed", "7"], check=True, timeout=60,
                       stdout=subprocess.DEVNULL)
        session_dir = os.path.join(world, sorted(d for d in os.listdir(world)
                                                 if os.path.isdir(os.path.join(world, d)))[0])
        # The server with TLS (a CA and a certificate made here by openssl) and
        # one write-role API key, as a deployment would run it.
        ca, ca_key = os.path.join(tmp, "ca.pem"), os.path.join(tmp, "ca.key")
        cert, key = os.path.join(tmp, "server.pem"), os.path.join(tmp, "server.key")
        csr, ext = os.path.join(tmp, "server.csr"), os.path.join(tmp, "san.ext")
        quiet = {"check": True, "timeout": 60, "stdout": subprocess.DEVNULL,
                 "stderr": subprocess.DEVNULL}
        subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout",
                        ca_key, "-out", ca, "-days", "2", "-subj", "/CN=flatvpr test CA"], **quiet)
        subprocess.run(["openssl", "req", "-new", "-newkey", "rsa:2048", "-nodes", "-keyout", key,
                        "-out", csr, "-subj", "/CN=localhost"], **quiet)
        with open(ext, "w") as f:
            f.write("subjectAltName=IP:127.0.0.1,DNS:localhost\n")
        subprocess.run(["openssl", "x509", "-req", "-in", csr, "-CA", ca, "-CAkey", ca_key,
                        "-CAcreateserial", "-out", cert, "-days", "2", "-extfile", ext], **quiet)
        api_key = "python-example-key"
        config = os.path.join(tmp, "server.jsonc")
        with open(config, "w") as f:
            json.dump({"api_keys": [{"name": "example", "role": "write",
                                     "sha256": hashlib.sha256(api_key.encode()).hexdigest()}]}, f)
        port = free_port()
        log = open(os.path.join(tmp, "server.log"), "w")
        server = subprocess.Popen([args.server_bin, "--listen", f"127.0.0.1:{port}",
                                   "--db", os.path.join(tmp, "flatvpr.db"), "--config", config,
                                   "--tls-cert", cert, "--tls-key", key,
                                   "--log-level", "warn"], stdout=log, stderr=log)
        try:
            if not wait_for_port(port, server):
                print("flatvpr-server did not start:", open(log.name).read(), file=sys.stderr)
                return 1
            # Without the key the server refuses the upload.
            refused = subprocess.run(
                [sys.executable, args.example, "--server", f"127.0.0.1:{port}", "--stubs",
                 args.stubs, "--session-dir", session_dir, "--tls-ca", ca, "--api-key", ""],
                capture_output=True, text=True, timeout=90, env={**os.environ, "FLATVPR_API_KEY": ""})
            if refused.returncode == 0 or "UNAUTHENTICATED" not in refused.stderr:
                print("the example without a key was not refused:", refused.stdout,
                      refused.stderr, file=sys.stderr)
                return 1
            example = subprocess.run(
                [sys.executable, args.example, "--server", f"127.0.0.1:{port}", "--stubs",
                 args.stubs, "--session-dir", session_dir, "--epochs", "2", "--tls-ca", ca,
                 "--api-key", api_key],
                capture_output=True, text=True, timeout=90)
            print(example.stdout)
            print(example.stderr, file=sys.stderr)
            if example.returncode != 0:
                print("example failed with", example.returncode, file=sys.stderr)
                return 1
            with open(os.path.join(session_dir, "poses.csv")) as f:
                frames = sum(1 for line in f if line.strip()) - 1  # minus the header
            expected = [rf"uploaded session \d+ '\S+': {frames} frames", r"map \d+ ready",
                        r"top place 1: ", r"top place 3: "]
            for pattern in expected:
                if not re.search(pattern, example.stdout):
                    print("missing in the example's output:", pattern, file=sys.stderr)
                    return 1
        finally:
            server.terminate()
            try:
                server.wait(timeout=20)
            except subprocess.TimeoutExpired:
                server.kill()
                server.wait()
            log.close()
        if server.returncode != 0:
            print("flatvpr-server exited with", server.returncode, file=sys.stderr)
            return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
