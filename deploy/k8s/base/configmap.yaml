# Server settings, passed to ship_server as flags by server.yaml.
apiVersion: v1
kind: ConfigMap
metadata:
  name: shipctl-server
  labels:
    app.kubernetes.io/name: shipctl
    app.kubernetes.io/component: server
data:
  # The shared session store: the Redis StatefulSet's Service (redis.yaml). Every replica can
  # load any session from it, so a session survives the loss of the replica that held it.
  SESSION_STORE: "redis://shipctl-redis:6379"
  # Connect and command timeout to Redis, seconds.
  SESSION_STORE_TIMEOUT_S: "0.25"
  MAX_SESSIONS: "1000"
  IDLE_TIMEOUT_S: "600"
  THREADS: "0"          # RPC worker threads (unary calls, stream steps); 0: 16 with --session_store (--threads)
  MAX_MESSAGE_BYTES: "4194304"
  # Must stay below terminationGracePeriodSeconds (30) in server.yaml.
  DRAIN_DEADLINE_S: "20"
  # Open client connections (lowered to fit the open-file limit, which ship_server raises to the
  # hard limit at start); pre-handshake connections are closed after 10 s, idle ones after 300 s.
  MAX_CONNECTIONS: "2048"
  # Open grpc.health.v1 Watch streams (health needs no token). The kubelet's probes use Check.
  MAX_HEALTH_WATCHERS: "100"
