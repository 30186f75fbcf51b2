#!/usr/bin/env bash
# Generates a local CA and certificates for ship_server TLS / mTLS (tests and
# local set-ups; not a production PKI).
#
#   scripts/gen-certs.sh DIR [CLIENT_CN ...]
#
# Writes into DIR (created if needed; keys mode 600):
#   ca.pem, ca.key                 the CA ("shipctl local CA")
#   server.pem, server.key         server certificate for localhost, 127.0.0.1 and ::1
#   client-CN.pem, client-CN.key   one client certificate per CLIENT_CN (default: operator);
#                                  with --tls_client_ca and no --tokens_file, ship_server
#                                  takes the CN as the caller's principal
# Idempotent: a file that exists and still verifies against ca.pem is kept, so
# re-running only fills in what is missing (a new CLIENT_CN, a deleted file).
# Needs the openssl CLI (Debian package openssl).
set -euo pipefail

if [[ $# -lt 1 || "$1" == -* ]]; then
  echo "usage: $0 DIR [CLIENT_CN ...]" >&2
  exit 2
fi
dir=$1
shift
clients=("$@")
((${#clients[@]})) || clients=(operator)
for cn in "${clients[@]}"; do
  if [[ ! "$cn" =~ ^[A-Za-z0-9._-]+$ ]]; then
    echo "gen-certs: client CN '$cn' must match [A-Za-z0-9._-]+" >&2
    exit 2
  fi
done
command -v openssl >/dev/null || { echo "gen-certs: openssl not found" >&2; exit 1; }

umask 077
mkdir -p "$dir"
cd "$dir"
tmp=$(mktemp -d ./.gen-certs.XXXXXX)
trap 'rm -rf "$tmp"' EXIT

ec_key=(-newkey ec -pkeyopt ec_paramgen_curve:prime256v1 -nodes)

# CA: reused while both halves exist.
if [[ ! -s ca.pem || ! -s ca.key ]]; then
  openssl req -x509 "${ec_key[@]}" -keyout "$tmp/ca.key" -out "$tmp/ca.pem" -days 3650 \
    -subj "/CN=shipctl local CA" \
    -addext "basicConstraints=critical,CA:TRUE" \
    -addext "keyUsage=critical,keyCertSign,cRLSign" 2>/dev/null
  mv "$tmp/ca.key" ca.key
  mv "$tmp/ca.pem" ca.pem
  rm -f server.pem client-*.pem  # signed by the old CA
fi

# leaf NAME CN EXTENSIONS: NAME.pem + NAME.key signed by the CA, unless a
# valid pair is already there. Written to a temporary name and renamed.
leaf() {
  local name=$1 cn=$2 ext=$3
  if [[ -s "$name.pem" && -s "$name.key" ]] &&
    openssl verify -CAfile ca.pem "$name.pem" >/dev/null 2>&1; then
    return 0
  fi
  printf '%s\n' "$ext" >"$tmp/$name.ext"
  openssl req -new "${ec_key[@]}" -keyout "$tmp/$name.key" -out "$tmp/$name.csr" \
    -subj "/CN=$cn" 2>/dev/null
  openssl x509 -req -in "$tmp/$name.csr" -CA ca.pem -CAkey ca.key \
    -set_serial "0x$(openssl rand -hex 16)" -days 825 -extfile "$tmp/$name.ext" \
    -out "$tmp/$name.pem" 2>/dev/null
  mv "$tmp/$name.key" "$name.key"
  mv "$tmp/$name.pem" "$name.pem"
}

leaf server localhost "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth
subjectAltName=DNS:localhost,IP:127.0.0.1,IP:::1"

for cn in "${clients[@]}"; do
  leaf "client-$cn" "$cn" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=clientAuth"
done

# Certificates are public; keys stay 600.
chmod 644 ca.pem server.pem client-*.pem
echo "gen-certs: $(pwd): ca.pem server.pem ${clients[*]/#/client-}" >&2
