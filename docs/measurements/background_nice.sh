#!/bin/bash
# How the "background nice" figures of docs/measurements/README.md were printed (2026-12-20, before plan.BACKGROUND_NICE existed):
# a realtime run of separate processes with the recorder and the trajectory node reniced as soon as they start.
#   docs/measurements/background_nice.sh RUNDIR NICE     (from the repo root; NICE 0 = as started)
# With BACKGROUND_NICE in place, NICE 0 no longer means "not niced": renice to 0 then undoes it.
run=$1; nice=$2; shift 2
rm -rf "$run"
timeout 300 .venv/bin/python -m vsc_ros run tvsc_two_link --mode realtime --duration 10 --out "$run" --no-figures \
    --json --allow-degraded "$@" > "$run.json" 2> "$run.err" &
bg=$!
for i in $(seq 1 200); do
  pids=$(pgrep -f "(mcap_recorder|trajectory_publisher).*$run/")
  [ "$(echo $pids | wc -w)" -ge 2 ] && break; sleep 0.1
done
renice -n "$nice" -p $pids > /dev/null   # as measured: each process's main thread (its executor), not its DDS threads
wait $bg
python3 -c "
import json; r = json.load(open('$run.json')); t = r['timing']; j = r['joints']
print('nice $nice', {k: t.get(k) for k in ('fresh_command_ratio', 'deadline_miss_ratio', 'skipped_ratio', 'overruns')},
      'TV %.0f / %.0f final %.4f / %.4f' % (j[0]['effort_total_variation'], j[1]['effort_total_variation'],
                                            j[0]['final_abs_error_rad'], j[1]['final_abs_error_rad']))"
