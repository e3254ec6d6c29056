# The SQLite database (flatvpr.db and its -wal/-shm files), mounted at
# /var/lib/flatvpr. ReadWriteOnce: one server at a time (SQLite, replicas: 1).
# Use block storage (the default class of most clusters); SQLite's locking is
# not safe on NFS-like shared file systems.
---
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: flatvpr-data
  labels:
    app.kubernetes.io/name: flatvpr-server
    app.kubernetes.io/component: database
spec:
  accessModes:
    - ReadWriteOnce
  resources:
    requests:
      # Sessions are stored dense (every frame's descriptor): a 5 km
      # session of 768-d float32 descriptors at one frame per metre is
      # about 15 MB; maps are far smaller. Size for the sessions you keep.
      storage: 10Gi
