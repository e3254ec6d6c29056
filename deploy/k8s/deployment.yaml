# flatvpr-server: ONE replica. The state is a SQLite file on a ReadWriteOnce
# volume, which one process may write; `Recreate` stops the old pod before the
# new one starts, so two servers never open the database together.
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: flatvpr-server
  labels:
    app.kubernetes.io/name: flatvpr-server
    app.kubernetes.io/component: server
spec:
  replicas: 1
  strategy:
    type: Recreate
  selector:
    matchLabels:
      app.kubernetes.io/name: flatvpr-server
      app.kubernetes.io/component: server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: flatvpr-server
        app.kubernetes.io/component: server
      # Prometheus' kubernetes_sd "pod" role, with the usual relabelling,
      # scrapes http://<pod>:9464/metrics (metrics_address in the ConfigMap).
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # The server talks to no Kubernetes API.
      automountServiceAccountToken: false
      enableServiceLinks: false
      # SIGTERM stops accepting RPCs, gives in-flight RPCs 2 s, cancels the
      # running jobs and closes the database; 30 s bounds the jobs' wait.
      terminationGracePeriodSeconds: 30
      securityContext:
        # The image's user (deploy/Containerfile: USER 10001:10001).
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        # The volume is made writable for group 10001 (first mount only).
        fsGroup: 10001
        fsGroupChangePolicy: OnRootMismatch
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: flatvpr-server
          # Built with deploy/Containerfile and pushed to your registry.
          image: flatvpr-server:0.1.0
          imagePullPolicy: IfNotPresent
          # The image's ENTRYPOINT adds --listen 0.0.0.0:50051 and
          # --db /var/lib/flatvpr/flatvpr.db; these args replace its CMD.
          args:
            - --config
            - /etc/flatvpr/flatvpr-server.jsonc
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            # Prometheus /metrics, plain HTTP (metrics_address, ConfigMap).
            - name: metrics
              containerPort: 9464
              protocol: TCP
          # Native gRPC probes call grpc.health.v1.Health/Check (service ""),
          # which the server registers and which needs no auth token. It
          # answers NOT_SERVING once shutdown has begun.
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 30
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 3
            failureThreshold: 3
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 20
            timeoutSeconds: 5
            failureThreshold: 3
          resources:
            # One job thread (training, map builds) keeps one core busy; the
            # map cache (map_cache_capacity) and uploads take the memory.
            requests:
              cpu: "1"
              memory: 1Gi
            limits:
              cpu: "2"
              memory: 4Gi
          securityContext:
            runAsNonRoot: true
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop:
                - ALL
          volumeMounts:
            - name: config
              mountPath: /etc/flatvpr
              readOnly: true
            - name: data
              mountPath: /var/lib/flatvpr
            # SQLite's temporary files, with a read-only root file system.
            - name: tmp
              mountPath: /tmp
      volumes:
        - name: config
          configMap:
            name: flatvpr-server-config
            items:
              - key: flatvpr-server.jsonc
                path: flatvpr-server.jsonc
        - name: data
          persistentVolumeClaim:
            claimName: flatvpr-data
        - name: tmp
          emptyDir:
            sizeLimit: 1Gi
