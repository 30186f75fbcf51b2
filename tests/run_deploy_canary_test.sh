#!/bin/bash
# tests/check_deploy.py must catch what it is for: each fault planted in a copy of deploy/ must
# make it fail with that fault's message, which the unchanged copy does not print. (The unchanged
# copy itself may fail, e.g. on a flag not on main yet: deploy_files_match_binaries judges that.)
set -euo pipefail
usage="usage: run_deploy_canary_test.sh SOURCE_DIR SHIP_SERVER SHIP_SIM SHIP_HEALTH_PROBE"
src=${1:?$usage}
bins=(--ship_server "${2:?$usage}" --ship_sim "${3:?$usage}" --ship_health_probe "${4:?$usage}")
check=$src/tests/check_deploy.py
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

fresh() {  # deploy/ and the two files the check reads besides it
  rm -rf "$tmp/tree"
  mkdir -p "$tmp/tree/server/service"
  cp -r "$src/deploy" "$tmp/tree/"
  cp "$src/CMakeLists.txt" "$tmp/tree/"
  cp "$src/server/service/ship_server.h" "$tmp/tree/server/service/"
}
# Without kubectl: the faults are this script's to find (deploy_files_match_binaries compares
# its rendering with `kubectl kustomize`).
run() { /usr/bin/python3 "$check" --source_dir "$tmp/tree" "${bins[@]}" --kubectl= >"$tmp/out" 2>&1; }

fresh
run || true
cp "$tmp/out" "$tmp/clean"

# shellcheck source=testing/canary.sh
source "$src/tests/testing/canary.sh"
canary_clean=$tmp/clean
d=$tmp/tree/deploy

plant compose-flag "r2 command: ship_server has no flag --no_such_flag_canary" \
  sed -i 's/      - --replica_id=r2/      - --replica_id=r2\n      - --no_such_flag_canary=1/' "$d/docker-compose.yml"
plant compose-sim-flag "sim command: ship_sim has no flag --scenarios" \
  sed -i 's/--scenario=/--scenarios=/' "$d/docker-compose.yml"
plant k8s-flag "StatefulSet shipctl-server container ship-server args: ship_server has no flag --max_sesions" \
  sed -i 's/--max_sessions=/--max_sesions=/' "$d/k8s/base/server.yaml"
plant dockerfile-flag "deploy/Dockerfile: HEALTHCHECK: ship_health_probe has no flag --timeout" \
  sed -i 's/"--timeout_s=2"\]/"--timeout=2"]/' "$d/Dockerfile"
plant compose-metrics-port "haproxy server r3 checks port 9464, but r3 --metrics_listen port is 9999" \
  sed -i '/^  r3:/,/^  haproxy:/s/--metrics_listen=0.0.0.0:9464/--metrics_listen=0.0.0.0:9999/' "$d/docker-compose.yml"
plant compose-published-port "publishes 127.0.0.1:9466:9465" \
  sed -i 's/127.0.0.1:9466:9464/127.0.0.1:9466:9465/' "$d/docker-compose.yml"
plant k8s-container-port "--listen port 50051 is no containerPort" \
  sed -i 's/containerPort: 50051/containerPort: 50052/' "$d/k8s/base/server.yaml"
plant k8s-scale "pod shipctl-server-3 is in no enabled haproxy server line" \
  sed -i 's/^  replicas: 3/  replicas: 4/' "$d/k8s/base/server.yaml"
plant k8s-undefined-var "\$(SESSION_STOR) is defined neither in env nor in envFrom" \
  sed -i 's/\$(SESSION_STORE)/$(SESSION_STOR)/' "$d/k8s/base/server.yaml"
plant k8s-liveness-is-readiness "livenessProbe and readinessProbe ask the same health service ''" \
  sed -i 's/service: shipctl.liveness/service: ""/' "$d/k8s/base/server.yaml"
plant k8s-image-latest "image shipctl-redis:latest is not pinned" \
  sed -i 's/image: shipctl-redis:0.1.0/image: shipctl-redis:latest/' "$d/k8s/base/redis.yaml"
plant k8s-grace-below-drain "terminationGracePeriodSeconds 22 is not above preStop 5 s + --drain_deadline_s 20" \
  sed -i 's/terminationGracePeriodSeconds: 30/terminationGracePeriodSeconds: 22/' "$d/k8s/base/server.yaml"
plant k8s-prod-without-pdb "overlays/prod: StatefulSet shipctl-server has no PodDisruptionBudget" \
  sed -i '/  - pdb.yaml/d' "$d/k8s/overlays/prod/kustomization.yaml"
plant k8s-patch-target "patch targets Deployment shipctl-haproxi, which is no resource of overlays/dev" \
  sed -i 's/name: shipctl-haproxy/name: shipctl-haproxi/' "$d/k8s/overlays/dev/resources.yaml"
plant k8s-unlisted-resource "base/networkpolicy.yaml is not in base/kustomization.yaml's resources" \
  sed -i '/  - networkpolicy.yaml/d' "$d/k8s/base/kustomization.yaml"
plant redis-aof "redis-server without --appendonly yes --appendfsync always" \
  sed -i 's/^            - always/            - everysec/' "$d/k8s/base/redis.yaml"
plant configmap-drift "ConfigMap shipctl-haproxy's haproxy.cfg differs from deploy/haproxy/haproxy.cfg" \
  sed -i 's/timeout connect 1s/timeout connect 2s/' "$d/haproxy/haproxy.cfg"
if [[ -x /usr/sbin/haproxy ]]; then
  plant haproxy-syntax "\`haproxy -c\` fails" \
    bash -c "sed -i 's/hash-type consistent/hash-type consistant/' '$d/haproxy/haproxy.cfg' && /usr/bin/python3 '$check' --source_dir '$tmp/tree' --update_haproxy_configmap >/dev/null"
fi
echo "the deploy check catches all $canaries planted faults"
