# The server's config file, mounted read-only at /etc/flatvpr (see
# deployment.yaml). Same keys as deploy/flatvpr-server.jsonc, which documents
# each one; deploy/check compares the key sets and starts the server with this
# text. listen_address and database_path are overridden by the image's
# ENTRYPOINT flags (0.0.0.0:50051, /var/lib/flatvpr/flatvpr.db).
#
# auth_token is a secret: when you set it, move this file into a Secret
# (kubectl create secret generic flatvpr-server-config
#  --from-file=flatvpr-server.jsonc) and use `secret: {secretName: ...}` for
# the config volume instead of `configMap:`.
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
      // Required before the Service is reachable from outside the namespace.
      "auth_token": "",
      // Overridden by the image: --db /var/lib/flatvpr/flatvpr.db (the PVC).
      "database_path": "/var/lib/flatvpr/flatvpr.db",
      // Memory: see resources.limits.memory in deployment.yaml.
      "map_cache_capacity": 8,
      // CPU: keep job_threads below resources.limits.cpu.
      "job_threads": 1,
      "job_queue_capacity": 16,
      "log_level": "info"
    }
