# ship_server's /metrics on each replica, through the headless Service shipctl-server-pods
# (port `metrics`), every 15 s.
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: shipctl-server
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: server
  endpoints:
    - port: metrics
      path: /metrics
      interval: 15s
---
# HAProxy's own Prometheus exporter (/metrics on the stats port of the Service `shipctl`).
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: shipctl-haproxy
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: haproxy
spec:
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: haproxy
  endpoints:
    - port: stats
      path: /metrics
      interval: 15s
