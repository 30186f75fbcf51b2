# Who may talk to whom. The gRPC port and Redis have no authentication inside the cluster
# (plaintext, no Redis password): only these paths are open. Needs a CNI that enforces
# NetworkPolicy (Calico, Cilium, ...); elsewhere the objects are accepted and do nothing.
# Monitoring: Prometheus runs in a namespace labelled shipctl.io/monitoring=true (label yours,
# or change the namespaceSelector below).
#
# ship_server: gRPC only from HAProxy; the metrics port from HAProxy (its health check is
# GET /metrics there) and from monitoring. The kubelet's probes are not subject to these rules.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: shipctl-server
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: server
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: shipctl
              app.kubernetes.io/component: haproxy
      ports:
        - port: grpc
          protocol: TCP
        - port: metrics
          protocol: TCP
    - from:
        - namespaceSelector:
            matchLabels:
              shipctl.io/monitoring: "true"
      ports:
        - port: metrics
          protocol: TCP
---
# Redis: only from the ship_server pods.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: shipctl-redis
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: redis
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: redis
  policyTypes: ["Ingress"]
  ingress:
    - from:
        - podSelector:
            matchLabels:
              app.kubernetes.io/name: shipctl
              app.kubernetes.io/component: server
      ports:
        - port: redis
          protocol: TCP
---
# HAProxy: the clients' entry point, gRPC from anywhere in the cluster; its stats/metrics port
# only from monitoring.
apiVersion: networking.k8s.io/v1
kind: NetworkPolicy
metadata:
  name: shipctl-haproxy
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: haproxy
spec:
  podSelector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: haproxy
  policyTypes: ["Ingress"]
  ingress:
    - ports:
        - port: grpc
          protocol: TCP
    - from:
        - namespaceSelector:
            matchLabels:
              shipctl.io/monitoring: "true"
      ports:
        - port: stats
          protocol: TCP
