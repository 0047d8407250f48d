#!/usr/bin/env bash
# Dev PKI for the secure profile (`make certs`): a local CA and the router's TLS server certificate.
#
#   deploy/secure/make-certs.sh [OUT_DIR] [HOST[,HOST...]]   (default: run/certs under the repo)
#   make certs HOST=router.lab,10.0.0.1
#
# Writes OUT_DIR/ca.pem (the root CA every client trusts: transport/link/tls/root_ca_certificate),
# OUT_DIR/ca.key, OUT_DIR/router.pem + OUT_DIR/router.key (the router's server certificate, SAN
# IP:127.0.0.1, DNS:localhost and each HOST given, as an IP or a DNS name, signed by the CA).
# The TLS clients check the router's address against the SAN: a router another host connects to
# needs its name or address here. Idempotent: a still valid CA is kept; the router certificate is
# kept while valid, signed by that CA and for the same hosts, else reissued. Files are written to
# a temporary directory first and moved into place, so a concurrent run never sees half a PKI.
# The CA key stays in OUT_DIR (owner-only): issue on an admin machine and copy only ca.pem to the
# clients' hosts and router.pem/router.key to the router's.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
out="${1:-$repo/run/certs}"
hosts="${2:-}"
days="${HF_CERT_DAYS:-825}"

san="IP:127.0.0.1,DNS:localhost"
IFS=',' read -r -a extra <<<"$hosts"
for h in "${extra[@]}"; do
  [[ -z "$h" ]] && continue
  [[ "$h" =~ ^[A-Za-z0-9.:_-]+$ ]] || { echo "make-certs: not a host name or address: '$h'" >&2; exit 2; }
  if [[ "$h" =~ ^[0-9.]+$ || "$h" == *:* ]]; then san="$san,IP:$h"; else san="$san,DNS:$h"; fi
done

command -v openssl >/dev/null || { echo "make-certs: openssl not found" >&2; exit 2; }

ca_valid() {
  [[ -s "$out/ca.pem" && -s "$out/ca.key" ]] || return 1
  openssl x509 -in "$out/ca.pem" -noout -checkend 86400 >/dev/null 2>&1  # valid for a day at least
}

router_valid() {
  [[ -s "$out/router.pem" && -s "$out/router.key" && "$(cat "$out/router.san" 2>/dev/null)" == "$san" ]] || return 1
  openssl x509 -in "$out/router.pem" -noout -checkend 86400 >/dev/null 2>&1 || return 1
  openssl verify -CAfile "$out/ca.pem" "$out/router.pem" >/dev/null 2>&1 || return 1
}

mkdir -p "$out"
# One writer at a time (parallel test runs, `make up` while tests run).
if command -v flock >/dev/null; then exec 9>"$out/.lock"; flock 9; fi

chmod 700 "$out"
if ca_valid && router_valid; then
  echo "make-certs: $out is up to date ($san)"
  exit 0
fi

tmp="$(mktemp -d "$out/.tmp.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT

if ca_valid; then
  cp "$out/ca.pem" "$out/ca.key" "$tmp/"
else
  # Root CA (EC P-256; OpenSSL 3 writes PKCS#8 keys, which rustls reads).
  openssl req -x509 -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 \
    -keyout "$tmp/ca.key" -out "$tmp/ca.pem" -days "$days" -subj "/CN=hapticflow CA" \
    -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
    2>/dev/null
fi

# Router server certificate: the TLS client (rustls/webpki) checks the SAN against the endpoint host.
openssl req -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 \
  -keyout "$tmp/router.key" -out "$tmp/router.csr" -subj "/CN=localhost" 2>/dev/null
cat >"$tmp/router.ext" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth
subjectAltName=$san
EXT
openssl x509 -req -in "$tmp/router.csr" -CA "$tmp/ca.pem" -CAkey "$tmp/ca.key" -CAcreateserial \
  -out "$tmp/router.pem" -days "$days" -extfile "$tmp/router.ext" 2>/dev/null

echo "$san" >"$tmp/router.san"
chmod 600 "$tmp/ca.key" "$tmp/router.key"
for f in ca.key ca.pem router.key router.pem router.san; do mv -f "$tmp/$f" "$out/$f"; done
echo "make-certs: wrote $out/{ca.pem,ca.key,router.pem,router.key} ($san)"
