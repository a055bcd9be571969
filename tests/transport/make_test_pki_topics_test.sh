#!/usr/bin/env bash
# The permissions of deploy/security/make_test_pki.sh stay in step with the topic names: every
# DDS topic of libs/transport (names.hpp) and services/common (runtime.hpp) is granted to some
# identity's writer and some identity's reader, and every topic a grant names exists.
#   make_test_pki_topics_test.sh SOURCE_DIR OUT_DIR
set -euo pipefail
src="$1"
out="$2"
"$src/deploy/security/make_test_pki.sh" -o "$out" -d 0 >/dev/null
topics="$(grep -ho '"colon3r/[A-Za-z]*"' \
  "$src/libs/transport/include/colon3r/transport/names.hpp" \
  "$src/services/common/include/colon3r/service/runtime.hpp" | tr -d '"' | sort -u)"
[[ -n "$topics" ]] || { echo "FAIL: no topic names found in names.hpp / runtime.hpp"; exit 1; }
granted() {  # publish | subscribe
  sed -n "/<$1>/,/<\/$1>/p" "$out"/*/permissions.xml | sed -n 's:.*<topic>\(.*\)</topic>.*:\1:p' |
    sort -u
}
pub="$(granted publish)"
sub="$(granted subscribe)"
fail=0
for t in $topics; do
  grep -qxF "$t" <<<"$pub" || { echo "FAIL: no identity may publish $t (make_test_pki.sh PUB[...])"; fail=1; }
  grep -qxF "$t" <<<"$sub" || { echo "FAIL: no identity may subscribe $t (make_test_pki.sh SUB[...])"; fail=1; }
done
for g in $(printf '%s\n%s\n' "$pub" "$sub" | sort -u); do
  grep -qxF "$g" <<<"$topics" ||
    { echo "FAIL: make_test_pki.sh grants '$g', which is no topic of names.hpp / runtime.hpp"; fail=1; }
done
[[ "$fail" == 0 ]] && echo "ok: $(wc -w <<<"$topics") topics, each granted to a writer and a reader"
exit "$fail"
