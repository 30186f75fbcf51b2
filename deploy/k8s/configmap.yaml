# Server settings, passed to ship_server as flags by deployment.yaml.
apiVersion: v1
kind: ConfigMap
metadata:
  name: shipctl-server
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
data:
  MAX_SESSIONS: "1000"
  IDLE_TIMEOUT_S: "600"
  THREADS: "0"          # RPC worker threads (unary calls and stream steps); 0: no cap, as --threads says
  MAX_MESSAGE_BYTES: "4194304"
  # Must stay below terminationGracePeriodSeconds (30) in deployment.yaml.
  DRAIN_DEADLINE_S: "20"
  # Open client connections (lowered to fit the open-file limit, which ship_server raises to the
  # hard limit at start); pre-handshake connections are closed after 10 s, idle ones after 300 s.
  MAX_CONNECTIONS: "2048"
  # Open grpc.health.v1 Watch streams (health needs no token). The kubelet's probes use Check.
  MAX_HEALTH_WATCHERS: "100"
