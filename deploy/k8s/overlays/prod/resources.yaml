# Requests and limits for production (base has the same; stated here so that the prod render
# never depends on base defaults). ship_server: 16 RPC workers with --session_store.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: shipctl-server
spec:
  template:
    spec:
      containers:
        - name: ship-server
          resources:
            requests:
              cpu: "1"
              memory: 512Mi
            limits:
              cpu: "2"
              memory: 1Gi
---
apiVersion: apps/v1
kind: Deployment
metadata:
  name: shipctl-haproxy
spec:
  template:
    spec:
      containers:
        - name: haproxy
          resources:
            requests:
              cpu: 200m
              memory: 64Mi
            limits:
              cpu: "1"
              memory: 256Mi
---
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: shipctl-redis
spec:
  template:
    spec:
      containers:
        - name: redis
          resources:
            requests:
              cpu: 250m
              memory: 256Mi
            limits:
              cpu: "1"
              memory: 512Mi
