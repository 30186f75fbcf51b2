# Voluntary disruptions (node drains, cluster upgrades) take one pod of each at a time.
# ship_server: the drained replica's sessions move to the others (HAProxy's ring, Redis).
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: shipctl-server
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: server
---
# HAProxy: the other instance keeps taking calls (the Service `shipctl`).
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: shipctl-haproxy
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: haproxy
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: haproxy
---
# Redis is one pod: evicting it is a store outage (calls about sessions answer UNAVAILABLE and
# the replicas turn not ready until it is back). maxUnavailable 1 lets node drains proceed;
# minAvailable 1 would block them until Redis is moved by hand.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: shipctl-redis
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: redis
spec:
  maxUnavailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: redis
