#!/usr/bin/env bash
# Certificates for Zenoh over mutual TLS (docs/SECURITY.md): a private CA, a teacher (server) certificate
# and one client certificate per worker. The workers' common names are what the teacher's access-control
# config (deploy/zenoh/acl-teacher.json5) matches, so name them as the ACL does.
#
#   deploy/make_certs.sh OUT_DIR SERVER_SANS [CLIENT_CN ...]
#   deploy/make_certs.sh certs "IP:10.77.0.1,DNS:teacher.lab" worker-1 worker-2
#
# SERVER_SANS are the names and addresses the workers connect to: Zenoh (rustls) checks the teacher's
# certificate against the host in `tls/HOST:PORT` using the subjectAltName only, never the CN.
# An existing CA in OUT_DIR is reused, so adding a worker later does not invalidate the others.
# Private keys are written 0600 and must never be committed (.gitignore lists *.key below deploy/).
# SERVER=router names the server certificate router.crt (CN cpdrl-router) for a router that listens
# instead of the teacher (deploy/zenoh/router-tls-acl.json5); the teacher then needs a client name too.
set -euo pipefail

if [[ $# -lt 2 ]]; then
  sed -n '2,14p' "$0" | sed 's/^# \{0,1\}//' >&2
  exit 2
fi
out=$1
server_sans=$2
shift 2
days=${CERT_DAYS:-825}
mkdir -p "$out"
umask 077

key() {  # ECDSA P-256 in PKCS#8: rustls reads it, and it is quick to make
  openssl genpkey -algorithm EC -pkeyopt ec_paramgen_curve:P-256 -out "$1" 2>/dev/null
}

sign() {  # sign() NAME CN EXTENSIONS: NAME.key/NAME.crt signed by the CA
  local name=$1 cn=$2 ext=$3
  key "$out/$name.key"
  openssl req -new -key "$out/$name.key" -subj "/CN=$cn" -out "$out/$name.csr" 2>/dev/null
  openssl x509 -req -in "$out/$name.csr" -CA "$out/ca.crt" -CAkey "$out/ca.key" -CAcreateserial \
    -days "$days" -sha256 -extfile <(printf '%s\n' "$ext") -out "$out/$name.crt" 2>/dev/null
  rm -f "$out/$name.csr"
  chmod 644 "$out/$name.crt"
}

if [[ ! -f "$out/ca.key" || ! -f "$out/ca.crt" ]]; then
  key "$out/ca.key"
  openssl req -x509 -new -key "$out/ca.key" -subj "/CN=cpdrl-ca" -days "$days" -sha256 \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    -out "$out/ca.crt" 2>/dev/null
  chmod 644 "$out/ca.crt"
fi

server=${SERVER:-teacher}
if [[ ! "$server" =~ ^[a-z][a-z0-9-]{0,31}$ ]]; then
  echo "make_certs.sh: SERVER '$server' is not a short lower-case name" >&2
  exit 2
fi
sign "$server" "cpdrl-$server" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=serverAuth
subjectAltName=$server_sans"

for cn in "$@"; do
  if [[ ! "$cn" =~ ^[A-Za-z0-9_.-]{1,64}$ ]]; then
    echo "make_certs.sh: client name '$cn' is not 1-64 characters of [A-Za-z0-9_.-]" >&2
    exit 2
  fi
  sign "$cn" "$cn" "basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature
extendedKeyUsage=clientAuth"
done
rm -f "$out/ca.srl"
echo "make_certs.sh: wrote $(cd "$out" && ls ./*.crt | tr '\n' ' ')in $out"
