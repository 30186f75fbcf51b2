# Smaller requests, so that the cluster fits a laptop (kind, minikube).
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
              cpu: 100m
              memory: 128Mi
            limits:
              cpu: "1"
              memory: 512Mi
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
              cpu: 50m
              memory: 32Mi
            limits:
              cpu: 500m
              memory: 128Mi
