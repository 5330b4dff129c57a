# How the idle recorder figures of docs/measurements/README.md were printed (issue 16): the recorder alone on a ROS domain, its CPU
# over 10 s from /proc/PID/stat, batched takes (0.01) against a callback per message (0). Run from the repo root.
#     bash docs/measurements/idle_recorder.sh
for ti in 0.01 0.0; do
  rm -rf /tmp/vsc_idle_bag
  ROS_DOMAIN_ID=211 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python -m vsc_ros.ros.nodes.mcap_recorder --ros-args --params-file config/tvsc_two_link.yaml -p bag_dir:=/tmp/vsc_idle_bag -p take_interval:=$ti > /dev/null 2>&1 &
  P=$!
  sleep 4
  a=$(awk '{print $14+$15}' /proc/$P/stat); sleep 10; b=$(awk '{print $14+$15}' /proc/$P/stat)
  echo "take_interval $ti idle cores $(echo "($b-$a)/100/10" | bc -l | cut -c1-6)"
  kill -INT $P; wait $P
done
