# Production: three ship_server replicas (HAProxy's ring r1..r3), two HAProxy instances, a
# PodDisruptionBudget for each workload, requests and limits on every container.
#   kubectl apply -k deploy/k8s/overlays/prod
apiVersion: kustomize.config.k8s.io/v1beta1
kind: Kustomization
resources:
  - ../../base
  - pdb.yaml
replicas:
  - name: shipctl-server
    count: 3
  - name: shipctl-haproxy
    count: 2
patches:
  - path: resources.yaml
