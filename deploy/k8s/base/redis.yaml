# The session store: one Redis with its append-only file on a PersistentVolume, fsync on every
# write (--appendfsync always), so that the sessions' state survives a Redis restart.
#
# Production: this single pod is a single point of failure (while it is down, calls about sessions
# fail; deploy/README.md). Use a managed Redis, or Redis Sentinel with replicas, and point
# SESSION_STORE (configmap.yaml) at it.
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: shipctl-redis
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: redis
spec:
  replicas: 1
  serviceName: shipctl-redis
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: redis
  template:
    metadata:
      labels:
        app.kubernetes.io/name: shipctl
        app.kubernetes.io/component: redis
    spec:
      # Redis fsyncs the AOF and exits on SIGTERM well within this.
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10002
        runAsGroup: 10002
        fsGroup: 10002
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: redis
          image: shipctl-redis:0.1.0  # deploy/redis/Dockerfile, tagged with the project version
          imagePullPolicy: IfNotPresent
          args:
            - /usr/bin/redis-server
            - --port
            - "6379"
            - --bind
            - 0.0.0.0
            # No password (the store URL has none): admit only the ship_server pods with a
            # NetworkPolicy.
            - --protected-mode
            - "no"
            - --dir
            - /data
            - --appendonly
            - "yes"
            - --appendfsync
            - always
          ports:
            - name: redis
              containerPort: 6379
              protocol: TCP
          volumeMounts:
            - name: data
              mountPath: /data
          resources:
            requests:
              cpu: 100m
              memory: 128Mi
            limits:
              cpu: "1"
              memory: 512Mi
          # PONG only once the AOF is loaded (LOADING before): not ready until then.
          readinessProbe:
            exec:
              command: ["/bin/sh", "-c", "redis-cli -p 6379 ping | grep -q PONG"]
            periodSeconds: 2
            timeoutSeconds: 2
            failureThreshold: 1
          livenessProbe:
            tcpSocket:
              port: 6379
            initialDelaySeconds: 10
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
  volumeClaimTemplates:
    - metadata:
        name: data
        labels:
          app.kubernetes.io/name: shipctl
          app.kubernetes.io/component: redis
      spec:
        accessModes: ["ReadWriteOnce"]
        resources:
          requests:
            storage: 1Gi
---
# Headless: the StatefulSet's serviceName; `shipctl-redis` resolves to the Redis pod while it is
# ready (SESSION_STORE in configmap.yaml).
apiVersion: v1
kind: Service
metadata:
  name: shipctl-redis
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: redis
spec:
  clusterIP: None
  selector:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: redis
  ports:
    - name: redis
      port: 6379
      targetPort: redis
      protocol: TCP
