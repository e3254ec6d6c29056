# In-cluster address of the server: flatvpr-server.<namespace>:50051
# (plaintext gRPC; put TLS in front, e.g. an ingress or a mesh, to leave the
# cluster).
---
apiVersion: v1
kind: Service
metadata:
  name: flatvpr-server
  labels:
    app.kubernetes.io/name: flatvpr-server
    app.kubernetes.io/component: server
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: flatvpr-server
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      protocol: TCP
      port: 50051
      targetPort: grpc
