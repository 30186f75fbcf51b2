# ship_server replicas, sharing the Redis session store (redis.yaml) behind HAProxy (haproxy.yaml),
# which hashes each call's x-shipctl-session header onto them (deploy/README.md).
#
# A StatefulSet rather than a Deployment: HAProxy 2.6 places a server on its consistent-hash ring
# by the server's position in its configuration (r1, r2, r3), so each position must name one
# stable replica. The pods are shipctl-server-0..2, resolvable as
# shipctl-server-N.shipctl-server-pods.<namespace>.svc.cluster.local, and haproxy.yaml maps
# r1..r3 onto them: every HAProxy instance, and HAProxy after a restart, hashes a session to the
# same pod. Scaling: change replicas here and the SHIPCTL_R<n>_ADDR variables in haproxy.yaml
# together (tests/check_deploy.py fails when they disagree).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: shipctl-server
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
spec:
  replicas: 3
  serviceName: shipctl-server-pods
  # The replicas do not depend on each other: start and replace them all at once, in any order.
  podManagementPolicy: Parallel
  # A rollout replaces one pod at a time, waiting until the new one has been ready for 5 s (HAProxy
  # has put it back in the ring by then: checks every 500 ms, one success) before the next.
  updateStrategy:
    type: RollingUpdate
  minReadySeconds: 5
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: server
  template:
    metadata:
      labels:
        app.kubernetes.io/name: shipctl
        app.kubernetes.io/component: server
      annotations:
        prometheus.io/scrape: "true"
        prometheus.io/port: "9464"
        prometheus.io/path: /metrics
    spec:
      # Longer than --drain_deadline_s (20): on SIGTERM the server turns NOT_SERVING, finishes
      # in-flight calls for up to 20 s (it exits as soon as none is left) and exits 0 before the
      # kubelet would SIGKILL it. Exit 3: the listener failed; the kubelet restarts the container.
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: ship-server
          image: shipctl:dev  # replace with your registry's image
          imagePullPolicy: IfNotPresent
          args:
            - /usr/local/bin/ship_server
            - --listen=0.0.0.0:50051
            - --allow_insecure_remote  # plaintext inside the cluster; for TLS see docs/security.md
            # Prometheus must reach the pod, so /metrics listens on every interface: plain HTTP, no
            # authentication (ship_server logs a WARNING). Keep the pod network private or add a
            # NetworkPolicy that admits only the scraper and HAProxy (its health check is
            # GET /metrics on this port).
            - --metrics_listen=0.0.0.0:9464  # plain HTTP, unauthenticated (see above)
            - --session_store=$(SESSION_STORE)
            - --session_store_timeout_s=$(SESSION_STORE_TIMEOUT_S)
            - --replica_id=$(POD_NAME)
            - --max_sessions=$(MAX_SESSIONS)
            - --idle_timeout_s=$(IDLE_TIMEOUT_S)
            - --threads=$(THREADS)
            - --max_message_bytes=$(MAX_MESSAGE_BYTES)
            - --drain_deadline_s=$(DRAIN_DEADLINE_S)
            - --max_connections=$(MAX_CONNECTIONS)
            - --max_health_watchers=$(MAX_HEALTH_WATCHERS)
          env:
            - name: POD_NAME  # shipctl-server-0..2: the replica's name in metrics and logs
              valueFrom:
                fieldRef:
                  fieldPath: metadata.name
          envFrom:
            - configMapRef:
                name: shipctl-server
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: metrics
              containerPort: 9464
              protocol: TCP
          resources:
            requests:
              cpu: 500m
              memory: 256Mi
            limits:
              cpu: "2"
              memory: 1Gi
          # Native gRPC probes (grpc.health.v1.Health/Check on the serving port).
          startupProbe:
            grpc:
              port: 50051
            periodSeconds: 2
            failureThreshold: 30
          readinessProbe:
            grpc:
              port: 50051
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 1  # NOT_SERVING during a drain takes the pod out at once
          livenessProbe:
            grpc:
              port: 50051
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
---
# Voluntary disruptions (node drains) take one replica at a time; its sessions move to the others.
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
