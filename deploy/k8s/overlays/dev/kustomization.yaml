# Development: one ship_server replica, one HAProxy, smaller requests.
#   kubectl apply -k deploy/k8s/overlays/dev
# HAProxy keeps its ring r1..r3: r2 and r3 name pods that do not exist, have no DNS record and
# stay DOWN, so every session hashes to r1 (shipctl-server-0).
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
replicas:
  - name: shipctl-server
    count: 1
  - name: shipctl-haproxy
    count: 1
patches:
  - path: resources.yaml
