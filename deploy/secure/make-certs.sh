#!/usr/bin/env bash
# Dev PKI for the secure profile (`make certs`): a local CA and the router's TLS server certificate.
#
#   deploy/secure/make-certs.sh [OUT_DIR]      (default: run/certs under the repo)
#
# Writes OUT_DIR/ca.pem (the root CA every client trusts: transport/link/tls/root_ca_certificate),
# OUT_DIR/ca.key, OUT_DIR/router.pem + OUT_DIR/router.key (the router's server certificate, SAN
# IP:127.0.0.1 and DNS:localhost, signed by the CA). Idempotent: existing, still valid files that
# match the CA are kept; otherwise everything is regenerated. Files are written to a temporary
# directory first and moved into place, so a concurrent run never sees half a PKI.
# Dev only: the CA key stays next to the certificates; never use these for a real deployment.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
out="${1:-$repo/run/certs}"
days="${HF_CERT_DAYS:-825}"

command -v openssl >/dev/null || { echo "make-certs: openssl not found" >&2; exit 2; }

valid() {
  [[ -s "$out/ca.pem" && -s "$out/ca.key" && -s "$out/router.pem" && -s "$out/router.key" ]] || return 1
  # still valid for at least a day, and the router certificate is signed by this CA
  openssl x509 -in "$out/ca.pem" -noout -checkend 86400 >/dev/null 2>&1 || return 1
  openssl x509 -in "$out/router.pem" -noout -checkend 86400 >/dev/null 2>&1 || return 1
  openssl verify -CAfile "$out/ca.pem" "$out/router.pem" >/dev/null 2>&1 || return 1
}

mkdir -p "$out"
# One writer at a time (parallel test runs, `make up` while tests run).
if command -v flock >/dev/null; then exec 9>"$out/.lock"; flock 9; fi

if valid; then
  echo "make-certs: $out is up to date"
  exit 0
fi

tmp="$(mktemp -d "$out/.tmp.XXXXXX")"
trap 'rm -rf "$tmp"' EXIT

# Root CA (EC P-256; OpenSSL 3 writes PKCS#8 keys, which rustls reads).
openssl req -x509 -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 \
  -keyout "$tmp/ca.key" -out "$tmp/ca.pem" -days "$days" -subj "/CN=hapticflow dev CA" \
  -addext "basicConstraints=critical,CA:TRUE" -addext "keyUsage=critical,keyCertSign,cRLSign" \
  2>/dev/null

# Router server certificate: the TLS client (rustls/webpki) checks the SAN against the endpoint host.
openssl req -new -nodes -newkey ec -pkeyopt ec_paramgen_curve:prime256v1 \
  -keyout "$tmp/router.key" -out "$tmp/router.csr" -subj "/CN=localhost" 2>/dev/null
cat >"$tmp/router.ext" <<EXT
basicConstraints=critical,CA:FALSE
keyUsage=critical,digitalSignature,keyEncipherment
extendedKeyUsage=serverAuth
subjectAltName=IP:127.0.0.1,DNS:localhost
EXT
openssl x509 -req -in "$tmp/router.csr" -CA "$tmp/ca.pem" -CAkey "$tmp/ca.key" -CAcreateserial \
  -out "$tmp/router.pem" -days "$days" -extfile "$tmp/router.ext" 2>/dev/null

chmod 600 "$tmp/ca.key" "$tmp/router.key"
for f in ca.key ca.pem router.key router.pem; do mv -f "$tmp/$f" "$out/$f"; done
echo "make-certs: wrote $out/{ca.pem,ca.key,router.pem,router.key}"
