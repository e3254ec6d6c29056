# flatvpr-server on Kubernetes: kubectl apply -k deploy/k8s [-n NAMESPACE]
# (or kubectl apply -f on each file). Requires Kubernetes >= 1.24 for the
# native gRPC probes of deployment.yaml (GA in 1.27).
---
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - configmap.yaml
  - pvc.yaml
  - deployment.yaml
  - service.yaml
