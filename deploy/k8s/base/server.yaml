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
    spec:
      # Scraping: overlays/monitoring (a ServiceMonitor). Deleting a pod (deploy/README.md,
      # "Kubernetes"): preStop sleeps 5 s while the endpoints controller and HAProxy's resolver
      # drop the pod (it still serves), then SIGTERM: readiness NOT_SERVING, in-flight calls
      # finish for up to --drain_deadline_s (20; it exits as soon as none is left), exit 0.
      # The grace period counts from the start of preStop: 30 > 5 + 20, so the kubelet never
      # SIGKILLs a drain. Exit 1: the listener failed; the kubelet restarts the container.
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      # Spread the replicas over nodes where the scheduler can: a node lost takes one replica.
      affinity:
        podAntiAffinity:
          preferredDuringSchedulingIgnoredDuringExecution:
            - weight: 100
              podAffinityTerm:
                topologyKey: kubernetes.io/hostname
                labelSelector:
                  matchLabels:
                    app.kubernetes.io/name: shipctl
                    app.kubernetes.io/component: server
      securityContext:
        runAsNonRoot: true
        runAsUser: 10001
        runAsGroup: 10001
        fsGroup: 10001
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: ship-server
          image: shipctl:0.1.0  # the project version (CMakeLists.txt); overlays set the registry
          imagePullPolicy: IfNotPresent
          args:
            - /usr/local/bin/ship_server
            - --listen=0.0.0.0:50051
            - --allow_insecure_remote  # plaintext inside the cluster; for TLS see docs/security.md
            # Prometheus must reach the pod, so /metrics listens on every interface: plain HTTP, no
            # authentication (ship_server logs a WARNING). networkpolicy.yaml admits only the
            # monitoring namespace and HAProxy (its health check is GET /metrics on this port).
            # The live view (/live, /api: every session's track; docs/live_view.md) shares the
            # port and, without a tokens file, is as open: the same policy bounds who reaches it.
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
          # Native gRPC probes (grpc.health.v1.Health/Check from the kubelet, GA since Kubernetes
          # 1.27): no process forked in the container per probe. They speak plaintext only; with
          # TLS use exec probes of ship_health_probe --tls_ca=... --service=... instead.
          # Liveness asks shipctl.liveness (the process runs and its gRPC threads answer; a drain
          # or a Redis outage leaves it SERVING), readiness asks "" (NOT_SERVING while draining
          # and while the session store is unreachable): deploy/README.md, "Health".
          # Start-up: liveness, so a replica whose store is down still finishes starting.
          startupProbe:
            grpc:
              port: 50051
              service: shipctl.liveness
            periodSeconds: 2
            failureThreshold: 30
          readinessProbe:
            grpc:
              port: 50051
              service: ""
            periodSeconds: 5
            timeoutSeconds: 2
            failureThreshold: 1  # NOT_SERVING takes the pod out of the endpoints at once
          # The drain closes the listener, so a probe during it cannot connect: 3 x 10 s covers
          # preStop + the whole drain (5 + 20 s), and a draining pod is never restarted.
          livenessProbe:
            grpc:
              port: 50051
              service: shipctl.liveness
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          lifecycle:
            preStop:
              exec:
                command: ["/bin/sleep", "5"]
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
