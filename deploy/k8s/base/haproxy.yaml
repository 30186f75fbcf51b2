# HAProxy: the clients' entry point (Service `shipctl`, port 50051, gRPC over h2c). It hashes each
# call's x-shipctl-session header onto the replicas r1..r3 (deploy/haproxy/haproxy.cfg, in the
# ConfigMap of haproxy-configmap.yaml), which are the pods of the server StatefulSet (server.yaml).
# Every instance maps r<n> to the same pod, so both instances send a session to the same replica.
# After changing the ConfigMap: kubectl rollout restart deployment/shipctl-haproxy.
apiVersion: apps/v1
kind: Deployment
metadata:
  name: shipctl-haproxy
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: haproxy
spec:
  replicas: 2
  selector:
    matchLabels:
      app.kubernetes.io/name: shipctl
      app.kubernetes.io/component: haproxy
  strategy:
    type: RollingUpdate
    rollingUpdate:
      maxUnavailable: 0
      maxSurge: 1
  template:
    metadata:
      labels:
        app.kubernetes.io/name: shipctl
        app.kubernetes.io/component: haproxy
    spec:
      # Longer than hard-stop-after (25 s, haproxy.cfg): the streams still open then are cut, and
      # their clients reconnect through the other instance, reaching the same replica.
      terminationGracePeriodSeconds: 30
      automountServiceAccountToken: false
      securityContext:
        runAsNonRoot: true
        runAsUser: 10003
        runAsGroup: 10003
        fsGroup: 10003
        seccompProfile:
          type: RuntimeDefault
      containers:
        - name: haproxy
          image: shipctl-haproxy:0.1.0  # deploy/haproxy/Dockerfile, tagged with the project version
          imagePullPolicy: IfNotPresent
          env:
            - name: POD_NAMESPACE
              valueFrom:
                fieldRef:
                  fieldPath: metadata.namespace
            # HAProxy's run-time resolver uses no search domains: full names. cluster.local is
            # the cluster's DNS domain; change it if yours differs.
            - name: SHIPCTL_R1_ADDR
              value: shipctl-server-0.shipctl-server-pods.$(POD_NAMESPACE).svc.cluster.local:50051
            - name: SHIPCTL_R2_ADDR
              value: shipctl-server-1.shipctl-server-pods.$(POD_NAMESPACE).svc.cluster.local:50051
            - name: SHIPCTL_R3_ADDR
              value: shipctl-server-2.shipctl-server-pods.$(POD_NAMESPACE).svc.cluster.local:50051
            # Spare slots (disabled in haproxy.cfg): after `kubectl scale statefulset
            # shipctl-server --replicas=4`, `set server shipctl/r4 state ready` on each instance's
            # runtime API takes the new pod into the ring without a restart.
            - name: SHIPCTL_R4_ADDR
              value: shipctl-server-3.shipctl-server-pods.$(POD_NAMESPACE).svc.cluster.local:50051
            - name: SHIPCTL_R5_ADDR
              value: shipctl-server-4.shipctl-server-pods.$(POD_NAMESPACE).svc.cluster.local:50051
            - name: SHIPCTL_HAPROXY_BIND
              value: ":50051"
            - name: SHIPCTL_HAPROXY_MONITOR_BIND
              value: ":8404"
            - name: SHIPCTL_HAPROXY_STATS
              value: /run/haproxy/admin.sock
          ports:
            - name: grpc
              containerPort: 50051
              protocol: TCP
            - name: stats
              containerPort: 8404
              protocol: TCP
          volumeMounts:
            - name: config
              mountPath: /etc/haproxy
              readOnly: true
            - name: run
              mountPath: /run/haproxy
          resources:
            requests:
              cpu: 200m
              memory: 64Mi
            limits:
              cpu: "1"
              memory: 256Mi
          # /healthz answers 200 while HAProxy runs (monitor-uri), whatever the replicas' state:
          # a replica outage must not restart the proxy.
          readinessProbe:
            httpGet:
              path: /healthz
              port: 8404
            periodSeconds: 5
            timeoutSeconds: 2
          livenessProbe:
            httpGet:
              path: /healthz
              port: 8404
            periodSeconds: 10
            timeoutSeconds: 2
            failureThreshold: 3
          securityContext:
            allowPrivilegeEscalation: false
            readOnlyRootFilesystem: true
            capabilities:
              drop: ["ALL"]
      volumes:
        - name: config
          configMap:
            name: shipctl-haproxy
        - name: run  # the runtime API socket (SHIPCTL_HAPROXY_STATS)
          emptyDir:
            medium: Memory
---
# The clients' Service: ship_client, ship_sim --server, the vessels connect to shipctl:50051.
apiVersion: v1
kind: Service
metadata:
  name: shipctl
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: haproxy
spec:
  type: ClusterIP
  selector:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: haproxy
  ports:
    - name: grpc
      port: 50051
      targetPort: grpc
      protocol: TCP
      appProtocol: grpc
    - name: stats
      port: 8404
      targetPort: stats
      protocol: TCP
      appProtocol: http
