#!/usr/bin/env bash
# timed.sh FILE LABEL COMMAND...: run COMMAND (printed first, as make would), then append "LABEL <wall seconds>" to
# FILE. The demo's time split (Makefile) is read from that file. Exits with COMMAND's status.
set -u
file=$1 label=$2
shift 2
echo "$*"
start=$(date +%s.%N)
"$@"
status=$?
end=$(date +%s.%N)
awk -v label="$label" -v a="$start" -v b="$end" 'BEGIN { printf "%s %.3f\n", label, b - a }' >> "$file"
exit $status
