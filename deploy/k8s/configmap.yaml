# The server's config file, mounted read-only at /etc/flatvpr (see
# deployment.yaml). Same keys as deploy/flatvpr-server.jsonc, which documents
# each one; deploy/check compares the key sets and starts the server with this
# text. listen_address and database_path are overridden by the image's
# ENTRYPOINT flags (0.0.0.0:50051, /var/lib/flatvpr/flatvpr.db).
#
# api_keys holds only SHA-256 hashes of the keys, so this file is no secret
# (auth_token would be: prefer api_keys). The server refuses to listen on
# 0.0.0.0 without a key; replace the placeholder hash with your key's
# (`printf %s "$KEY" | sha256sum`).
---
apiVersion: v1
kind: ConfigMap
metadata:
  name: flatvpr-server-config
  labels:
    app.kubernetes.io/name: flatvpr-server
    app.kubernetes.io/component: server
data:
  flatvpr-server.jsonc: |
    // flatvpr-server config (JSON with comments); keys and defaults:
    // deploy/flatvpr-server.jsonc.
    {
      // Overridden by the image: --listen 0.0.0.0:50051.
      "listen_address": "0.0.0.0:50051",
      "max_message_bytes": 4194304,
      "worker_threads": 0,
      // Replace the placeholder (it matches no key) with your keys' SHA-256.
      "api_keys": [
        {"name": "ops", "role": "admin", "sha256":
          "0000000000000000000000000000000000000000000000000000000000000000"}
      ],
      "auth_token": "",
      "insecure": false,
      // TLS (PEM files, e.g. from a Secret mounted beside the config);
      // empty: plaintext inside the cluster.
      "tls_cert_path": "",
      "tls_key_path": "",
      "tls_client_ca_path": "",
      // Overridden by the image: --db /var/lib/flatvpr/flatvpr.db (the PVC).
      "database_path": "/var/lib/flatvpr/flatvpr.db",
      // Memory: see resources.limits.memory in deployment.yaml.
      "map_cache_capacity": 8,
      // CPU: keep job_threads below resources.limits.cpu.
      "job_threads": 1,
      "job_queue_capacity": 16,
      // What the server accepts; deploy/flatvpr-server.jsonc explains each.
      // RESOURCE_EXHAUSTED beyond a limit, UNAVAILABLE beyond the two
      // overload ones (max_inflight_requests, max_open_streams).
      "limits": {
        "max_sessions": 100000,
        "max_maps": 100000,
        "max_session_frames": 1000000,
        "max_inflight_requests": 256,
        "max_open_streams": 1024,
        "max_streams_per_connection": 100,
        "max_localize_streams": 256,
        "max_localize_particles": 100000,
        "max_pose_graph_nodes": 50000,
        "max_pose_graph_edges": 250000,
        "max_pose_graph_iterations": 1000,
        "max_queries_per_request": 4096,
        "max_reconstruct_points": 100000,
        "max_import_map_bytes": 1073741824,
        // Within the pod's 4Gi memory limit (deployment.yaml): uploads in
        // flight 1 GiB, one job 1.5 GiB, the rest for the map cache.
        "max_inflight_upload_bytes": 1073741824,
        "max_job_memory_bytes": 1610612736,
        "max_streams_per_client": 256,
        "stream_idle_timeout_ms": 60000,
        "max_connections": 256,
        "max_connections_per_peer": 64,
        "max_concurrent_streams": 128,
        "handshake_timeout_ms": 10000,
        "keepalive_time_ms": 60000,
        "keepalive_timeout_ms": 20000,
        "connection_idle_timeout_ms": 300000,
        "connection_max_age_ms": 7200000,
        "connection_max_age_grace_ms": 600000
      },
      // Prometheus /metrics on the container port "metrics" (no secrets in
      // it; see deployment.yaml's prometheus.io annotations).
      "metrics_address": "0.0.0.0:9464",
      "log_level": "info"
    }
