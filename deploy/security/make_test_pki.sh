#!/usr/bin/env bash
# A TEST public-key infrastructure for Colon3R's DDS Security profile (deploy/cyclonedds/secure.xml):
# an identity CA, one identity certificate per service, a permissions CA, and the governance and
# per-service permissions documents signed (S/MIME) by the permissions CA. For test rigs and
# bring-up only: a hospital deployment uses its own CA and keeps the CA keys off the nodes.
#
#   deploy/security/make_test_pki.sh [-o OUT] [-d DOMAINS] [-v DAYS] [-n ORG] [-O] [-f] [-h]
#
#   -o OUT      output directory (default deploy/security/out, ignored by git: never commit keys)
#   -d DOMAINS  DDS domain ids the governance and permissions cover: "0" (default) or a range
#               "0-9", at most 230; every node of a run uses the same domain id (deploy/README.md)
#   -v DAYS     validity of the identity certificates and the grants (default 365; CAs: 10 years)
#   -n ORG      organisation in the subject names (default "Colon3R Test")
#   -O          open permissions: every identity may publish and subscribe every topic (bring-up,
#               ddsperf); default: each service only the topics it owns or consumes (SERVICES.md §3)
#   -f          force: throw away OUT's keys and certificates and make new ones
#   -h          this text
#
# Idempotent: a second run keeps the existing keys and certificates and only rewrites (and
# re-signs) a governance or permissions document whose content changed. It writes
#
#   OUT/private/{identity_ca,permissions_ca}_key.pem  CA keys: keep them on the machine that signs
#   OUT/ca/identity_ca.pem, OUT/ca/permissions_ca.pem  the two CA certificates (public)
#   OUT/governance.xml, OUT/governance.p7s          domain-wide protection rules (signed)
#   OUT/<identity>/identity.pem                     the service's certificate (signed by identity CA)
#   OUT/<identity>/identity_key.pem                 its private key (mode 600, unencrypted: the
#                                                   service reads it at start, unattended)
#   OUT/<identity>/permissions.xml, permissions.p7s its grant (signed by the permissions CA)
#
# for the identities ingest teacher reliability student gate mapper monitor. A node gets ca/,
# governance.p7s and the <identity>/ folders of the services it runs, never private/.
# Keys are EC P-256 (prime256v1), signatures ECDSA with SHA-256: what Cyclone DDS's builtin
# authentication plugin accepts besides RSA-2048.
set -euo pipefail

IDENTITIES=(ingest teacher reliability student gate mapper monitor)

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
out="$here/out"
domains="0"
days=365
org="Colon3R Test"
open_topics=0
force=0

usage() { sed -n '2,/^set -euo/p' "$0" | sed '$d' | sed 's/^# \{0,1\}//'; }

while getopts "o:d:v:n:Ofh" opt; do
  case "$opt" in
    o) out="$OPTARG" ;;
    d) domains="$OPTARG" ;;
    v) days="$OPTARG" ;;
    n) org="$OPTARG" ;;
    O) open_topics=1 ;;
    f) force=1 ;;
    h) usage; exit 0 ;;
    *) usage >&2; exit 2 ;;
  esac
done

command -v openssl >/dev/null || { echo "make_test_pki: openssl not found" >&2; exit 2; }
[[ "$days" =~ ^[0-9]+$ && "$days" -ge 1 ]] || { echo "make_test_pki: -v wants days >= 1" >&2; exit 2; }
if [[ "$domains" =~ ^[0-9]+$ ]]; then
  domains_xml="<id>$domains</id>"
elif [[ "$domains" =~ ^([0-9]+)-([0-9]+)$ ]] && (( BASH_REMATCH[1] <= BASH_REMATCH[2] )); then
  domains_xml="<id_range><min>${BASH_REMATCH[1]}</min><max>${BASH_REMATCH[2]}</max></id_range>"
else
  echo "make_test_pki: -d wants a domain id or a range MIN-MAX, not '$domains'" >&2; exit 2
fi
# Cyclone's governance / permissions parser refuses a domain id above 230 (the DDS maximum):
# participant creation then fails with "Can not parse governance file".
for d in ${domains//-/ }; do
  (( d <= 230 )) || { echo "make_test_pki: -d $domains: domain ids go up to 230" >&2; exit 2; }
done
[[ "$org" =~ ^[A-Za-z0-9\ ._-]+$ ]] || { echo "make_test_pki: -n: letters, digits, space . _ - only" >&2; exit 2; }

if [[ "$force" == 1 && -d "$out" ]]; then
  rm -rf "$out/private" "$out/ca" "$out/governance.xml" "$out/governance.p7s"
  for id in "${IDENTITIES[@]}"; do rm -rf "${out:?}/$id"; done
fi

umask 077
mkdir -p "$out/private" "$out/ca"
chmod 700 "$out/private"

log() { echo "make_test_pki: $*"; }

# Subject names: written in the order the permissions documents name them.
subject_dn() { printf '/C=NL/O=%s/CN=%s' "$org" "$1"; }        # openssl -subj form
subject_grant() { printf 'CN=%s,O=%s,C=NL' "$1" "$org"; }       # permissions <subject_name>

ca_ext="$(mktemp)"
leaf_ext="$(mktemp)"
trap 'rm -f "$ca_ext" "$leaf_ext"' EXIT
cat >"$ca_ext" <<'EOF'
basicConstraints = critical, CA:TRUE
keyUsage = critical, keyCertSign, cRLSign, digitalSignature
subjectKeyIdentifier = hash
EOF
cat >"$leaf_ext" <<'EOF'
basicConstraints = critical, CA:FALSE
keyUsage = critical, digitalSignature, keyAgreement
extendedKeyUsage = clientAuth, serverAuth
subjectKeyIdentifier = hash
authorityKeyIdentifier = keyid
EOF

make_ca() {  # name common-name
  local key="$out/private/$1_key.pem" cert="$out/ca/$1.pem"
  if [[ -s "$key" && -s "$cert" ]]; then
    log "keep $cert"
    return
  fi
  openssl ecparam -name prime256v1 -genkey -noout -out "$key"
  openssl req -new -x509 -sha256 -days 3650 -key "$key" -subj "$(subject_dn "$2")" \
    -extensions v3_ca -config <(printf '[req]\ndistinguished_name=dn\n[dn]\n[v3_ca]\n'; cat "$ca_ext") \
    -out "$cert"
  chmod 644 "$cert"
  log "made $cert"
}

make_identity() {  # identity
  local dir="$out/$1"
  local key="$dir/identity_key.pem" cert="$dir/identity.pem" csr
  mkdir -p "$dir"
  chmod 755 "$dir"
  if [[ -s "$key" && -s "$cert" ]] &&
     openssl verify -CAfile "$out/ca/identity_ca.pem" "$cert" >/dev/null 2>&1; then
    log "keep $cert"
    return
  fi
  csr="$(mktemp)"
  openssl ecparam -name prime256v1 -genkey -noout -out "$key"
  openssl req -new -sha256 -key "$key" -subj "$(subject_dn "$1")" -out "$csr"
  openssl x509 -req -sha256 -days "$days" -in "$csr" \
    -CA "$out/ca/identity_ca.pem" -CAkey "$out/private/identity_ca_key.pem" \
    -CAcreateserial -CAserial "$out/private/identity_ca.srl" -extfile "$leaf_ext" -out "$cert" 2>/dev/null
  rm -f "$csr"
  chmod 600 "$key"
  chmod 644 "$cert"
  log "made $cert"
}

# Writes $2 from stdin when the content differs (or $2 is missing), then (re)signs it into $3.
sign_if_changed() {  # tmp-content target.xml target.p7s
  local tmp="$1" xml="$2" p7s="$3"
  if [[ -s "$xml" && -s "$p7s" ]] && cmp -s "$tmp" "$xml" &&
     openssl smime -verify -in "$p7s" -CAfile "$out/ca/permissions_ca.pem" -out /dev/null >/dev/null 2>&1; then
    rm -f "$tmp"
    log "keep $p7s"
    return
  fi
  mv "$tmp" "$xml"
  chmod 644 "$xml"
  openssl smime -sign -text -in "$xml" -out "$p7s" \
    -signer "$out/ca/permissions_ca.pem" -inkey "$out/private/permissions_ca_key.pem"
  chmod 644 "$p7s"
  log "signed $p7s"
}

# Topics each service writes / reads: the exact DDS topic names of libs/transport's
# colon3r/transport/names.hpp (and services/common's kRunManifestTopic), as the services create
# their writers and readers (services/*/…_service.cpp, services/common/src/runtime.cpp). An exact
# name, not a "*Name*" pattern: a renamed or new topic is then refused loudly instead of being
# granted by accident; `ctest -R security` checks that every topic of names.hpp is granted to a
# writer and a reader. Every service writes its heartbeat (HEARTBEAT_PUB); monitor (also the
# identity of `colon3r launch`'s own participant) only reads.
HEARTBEAT_PUB="colon3r/Heartbeat"
declare -A PUB SUB
PUB[ingest]="colon3r/SourceWindow colon3r/TargetWindow colon3r/LiveWindow colon3r/RunManifest"
SUB[ingest]="colon3r/Control"
PUB[teacher]="colon3r/TeacherPrediction colon3r/TeacherWeightsRequest"
SUB[teacher]="colon3r/TargetWindow colon3r/TeacherWeightsManifest colon3r/TeacherWeightsChunk colon3r/Control"
PUB[reliability]="colon3r/ReliabilityMap"
SUB[reliability]="colon3r/TargetWindow colon3r/TeacherPrediction colon3r/Control"
# The trainer: its weights and statistics, and the Control commands that pace the run.
PUB[student]="colon3r/GateStats colon3r/TeacherWeightsManifest colon3r/TeacherWeightsChunk colon3r/Control"
SUB[student]="colon3r/SourceWindow colon3r/TargetWindow colon3r/ReliabilityMap colon3r/GateDecision colon3r/RunManifest colon3r/Heartbeat colon3r/TeacherWeightsRequest"
PUB[gate]="colon3r/GateDecision colon3r/GateLog"
SUB[gate]="colon3r/GateStats colon3r/Control colon3r/Heartbeat colon3r/MapSummary"
PUB[mapper]="colon3r/MapSummary colon3r/TeacherWeightsRequest"
SUB[mapper]="colon3r/LiveWindow colon3r/TeacherWeightsManifest colon3r/TeacherWeightsChunk colon3r/Control"
PUB[monitor]=""
SUB[monitor]="colon3r/Heartbeat colon3r/GateLog colon3r/GateStats colon3r/GateDecision colon3r/MapSummary"

topics_xml() {  # patterns...
  local t
  for t in "$@"; do printf '            <topic>%s</topic>\n' "$t"; done
}

governance_xml() {
  cat <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<!-- Colon3R DDS Security governance (made by deploy/security/make_test_pki.sh; signed copy:
     governance.p7s). Every participant must authenticate (no unauthenticated peers) and be
     allowed by its permissions to join; discovery and liveliness traffic is encrypted; every
     topic's payload is encrypted with AES-GCM (data_protection_kind ENCRYPT) and its submessages
     are authenticated (metadata_protection_kind SIGN: AES-GMAC, so the multi-MB tensor payloads
     are encrypted once, not twice). rtps_protection_kind NONE: whole-message protection on top
     would encrypt or sign every byte a second time. -->
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_governance.xsd">
  <domain_access_rules>
    <domain_rule>
      <domains>
        $domains_xml
      </domains>
      <allow_unauthenticated_participants>false</allow_unauthenticated_participants>
      <enable_join_access_control>true</enable_join_access_control>
      <discovery_protection_kind>ENCRYPT</discovery_protection_kind>
      <liveliness_protection_kind>ENCRYPT</liveliness_protection_kind>
      <rtps_protection_kind>NONE</rtps_protection_kind>
      <topic_access_rules>
        <topic_rule>
          <topic_expression>*</topic_expression>
          <enable_discovery_protection>true</enable_discovery_protection>
          <enable_liveliness_protection>true</enable_liveliness_protection>
          <enable_read_access_control>true</enable_read_access_control>
          <enable_write_access_control>true</enable_write_access_control>
          <metadata_protection_kind>SIGN</metadata_protection_kind>
          <data_protection_kind>ENCRYPT</data_protection_kind>
        </topic_rule>
      </topic_access_rules>
    </domain_rule>
  </domain_access_rules>
</dds>
EOF
}

permissions_xml() {  # identity not_before not_after
  local id="$1" pub sub
  if [[ "$open_topics" == 1 ]]; then
    pub="*"; sub="*"
  else
    pub="${PUB[$id]}"; sub="${SUB[$id]}"
    [[ "$id" == monitor ]] || pub="$pub $HEARTBEAT_PUB"
  fi
  cat <<EOF
<?xml version="1.0" encoding="UTF-8"?>
<!-- Permissions of the Colon3R service "$id" (made by deploy/security/make_test_pki.sh; signed
     copy: permissions.p7s). $( [[ "$open_topics" == 1 ]] && echo "OPEN: every topic (bring-up / benchmarks)." || echo "Only the topics this service owns or consumes (SERVICES.md §3)." ) -->
<dds xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
     xsi:noNamespaceSchemaLocation="http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_permissions.xsd">
  <permissions>
    <grant name="colon3r_${id}">
      <subject_name>$(subject_grant "$id")</subject_name>
      <validity>
        <not_before>$2</not_before>
        <not_after>$3</not_after>
      </validity>
      <allow_rule>
        <domains>
          $domains_xml
        </domains>
EOF
  # shellcheck disable=SC2086  # word splitting of the pattern lists is intended
  # Any partition (without <partitions> only the default partition is allowed; a run id or a
  # tool such as ddsperf may use named ones): the topics are the boundary.
  if [[ -n "${pub// /}" ]]; then
    printf '        <publish>\n          <topics>\n'
    set -f; topics_xml $pub; set +f
    printf '          </topics>\n          <partitions>\n            <partition>*</partition>\n          </partitions>\n        </publish>\n'
  fi
  # shellcheck disable=SC2086
  if [[ -n "${sub// /}" ]]; then
    printf '        <subscribe>\n          <topics>\n'
    set -f; topics_xml $sub; set +f
    printf '          </topics>\n          <partitions>\n            <partition>*</partition>\n          </partitions>\n        </subscribe>\n'
  fi
  cat <<EOF
      </allow_rule>
      <default>DENY</default>
    </grant>
  </permissions>
</dds>
EOF
}

make_ca identity_ca "Colon3R Test Identity CA"
make_ca permissions_ca "Colon3R Test Permissions CA"

tmp="$(mktemp)"
governance_xml >"$tmp"
sign_if_changed "$tmp" "$out/governance.xml" "$out/governance.p7s"

# Grant validity follows the identity certificate of each service (so that a rerun does not
# change a document whose certificate it keeps).
for id in "${IDENTITIES[@]}"; do
  make_identity "$id"
  not_before="$(date -u -d "$(openssl x509 -in "$out/$id/identity.pem" -noout -startdate | cut -d= -f2)" +%Y-%m-%dT%H:%M:%S)"
  not_after="$(date -u -d "$(openssl x509 -in "$out/$id/identity.pem" -noout -enddate | cut -d= -f2)" +%Y-%m-%dT%H:%M:%S)"
  tmp="$(mktemp)"
  permissions_xml "$id" "$not_before" "$not_after" >"$tmp"
  sign_if_changed "$tmp" "$out/$id/permissions.xml" "$out/$id/permissions.p7s"
done

chmod 755 "$out" "$out/ca"
log "done: $out (identities: ${IDENTITIES[*]}; domains $domains;$( [[ "$open_topics" == 1 ]] && echo " OPEN topics;" ) CA keys in $out/private)"
