# The replicas' headless Service: the StatefulSet's serviceName (server.yaml), which gives each
# pod its DNS name shipctl-server-N.shipctl-server-pods.<namespace>.svc.cluster.local for HAProxy
# (haproxy.yaml). Only ready pods have a record, so a draining pod (NOT_SERVING) also leaves the
# ring by name. Clients do not use it: they connect to the `shipctl` Service (HAProxy), which
# sends every call about a session to the replica the session's id hashes to.
apiVersion: v1
kind: Service
metadata:
  name: shipctl-server-pods
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
    - name: metrics
      port: 9464
      targetPort: metrics
      protocol: TCP
      appProtocol: http
