# The shipctl cluster (deploy/README.md, "Kubernetes"): HAProxy in front of three ship_server
# replicas sharing one Redis. Apply an overlay rather than this directory:
#   kubectl apply -k deploy/k8s/overlays/prod     (or overlays/dev; overlays/monitoring adds
#                                                  the Prometheus ServiceMonitors)
# tests/check_deploy.py renders the overlays (with `kubectl kustomize` when installed, else
# itself) and checks them against the binaries.
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - configmap.yaml
  - server.yaml
  - service.yaml
  - redis.yaml
  - haproxy-configmap.yaml
  - haproxy.yaml
  - networkpolicy.yaml
