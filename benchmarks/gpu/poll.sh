#!/usr/bin/env bash
# One poll of a campaign on the device machine: the status lines, each run's last progress line, and everything
# written so far (no checkpoints) packed into $OUT/NAME.tgz (NAME: the campaign directory's name, so that two polls
# in one call keep both archives), so that a machine lost between polls loses only one interval.
#   bash benchmarks/gpu/poll.sh [R]      (R: the campaign directory, default /tmp/cmp)
R=${1:-/tmp/cmp}
tail -n 6 "$R/status" 2>/dev/null
for f in "$R"/*.log "$R"/*/logs/*.log; do
  [ -f "$f" ] && echo "${f#"$R"/}: $(tail -c 400 "$f" | tr '\r' '\n' | grep -v '^$' | tail -n 1)"
done
if [ -n "${OUT:-}" ]; then
  tgz="$OUT/$(basename "$R").tgz"
  tar czf "$tgz" -C "$(dirname "$R")" --exclude='*.pt' --exclude='*.onnx' --exclude='events.out*' \
    "$(basename "$R")" 2>/dev/null
  ls -la "$tgz" | awk '{print "packed", $5, "bytes"}'
fi
