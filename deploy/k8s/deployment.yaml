# ship_server replicas. Sessions live in one replica's memory: see deploy/README.md for routing
# (a session-id header hashed by Envoy) and what a client does on NOT_FOUND.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: shipctl-server
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: server
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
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
            # NetworkPolicy that admits only the scraper; or bind 127.0.0.1 and use a sidecar.
            - --metrics_listen=0.0.0.0:9464  # plain HTTP, unauthenticated (see above)
            - --max_sessions=$(MAX_SESSIONS)
            - --idle_timeout_s=$(IDLE_TIMEOUT_S)
            - --threads=$(THREADS)
            - --max_message_bytes=$(MAX_MESSAGE_BYTES)
            - --drain_deadline_s=$(DRAIN_DEADLINE_S)
            - --max_connections=$(MAX_CONNECTIONS)
            - --max_health_watchers=$(MAX_HEALTH_WATCHERS)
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
