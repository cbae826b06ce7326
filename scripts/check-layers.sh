#!/usr/bin/env bash
# Checks the include graph of the rooms: every #include "..." of a room's sources names a header
# of the room itself or of a room below it. Prints each include that runs upwards; exits 1 if any.
#   common < engine, storage, render, study < server < api < cli;  engine < deploy < server;
#   engine, render, server < bench < cli (bench times whole jobs through the server's runner);
#   common < matfile < api, cli (MAT-file reading: the only room that includes <matio.h>)
set -euo pipefail
cd "$(dirname "$0")/.."
declare -A allowed=(
  [common]="common"
  [engine]="common engine"
  [storage]="common storage"
  [render]="common render"
  [study]="common study"
  [matfile]="common matfile"
  [deploy]="common engine deploy"
  [server]="common engine storage render study deploy server"
  [api]="common engine storage render study deploy server matfile api"
  [bench]="common engine storage render study deploy server bench"
  [cli]="common engine storage render study deploy server matfile api bench cli"
)
rooms="common engine storage render study matfile deploy server api bench cli"
# The room a header belongs to: jointlab/<room>/..., jointlab/x.h (common), or a file of one room.
room_of() {
  local inc=$1 r
  case $inc in
    jointlab/*/*) r=${inc#jointlab/}; echo "${r%%/*}"; return ;;
    jointlab/*) echo common; return ;;
  esac
  for r in $rooms; do
    if [ -n "$(find "$r" -name "$(basename "$inc")" -print -quit 2>/dev/null)" ]; then
      echo "$r"
      return
    fi
  done
  echo unknown
}
bad=0
for room in $rooms; do
  [ -d "$room" ] || continue
  while IFS= read -r line; do
    file=${line%%:*}
    inc=$(sed -n 's/.*#include "\([^"]*\)".*/\1/p' <<<"${line#*:}")
    # A header of the including file's own room wins (same basename in two rooms).
    if [ -n "$(find "$room" -name "$(basename "$inc")" -print -quit)" ]; then continue; fi
    owner=$(room_of "$inc")
    case " ${allowed[$room]} " in
      *" $owner "*) ;;
      *) echo "layers: $file includes \"$inc\" of room '$owner', above '$room'"; bad=1 ;;
    esac
  done < <(grep -rn --include='*.h' --include='*.cpp' '#include "' "$room" | sed 's/:[0-9]*:/:/')
done
# Third-party headers stay in their room: libmatio's <matio.h> in matfile only.
while IFS= read -r file; do
  case $file in
    matfile/*) ;;
    *) echo "layers: $file includes <matio.h>, which only the room 'matfile' may"; bad=1 ;;
  esac
done < <(grep -rl --include='*.h' --include='*.cpp' '#include <matio.h>' $rooms 2>/dev/null || true)
if [ "$bad" -eq 0 ]; then echo "layers: every include runs downwards ($rooms)"; fi
exit "$bad"
