"""How the hot-standby figures of docs/measurements/README.md were read from bags (issue 21): per bag of `vsc-ros
bench faults --out DIR`
or `vsc-ros run --out DIR`, (1) the command stream's tags (who commanded, term) at each change, with the state
stamp relative to state 0; (2) the three largest gaps between consecutive states over the run (ms, at ms);
(3) per 10 ms of the first 300 ms: states answered by term 1 (or an untagged controller)
/ states published, the largest answer latency (recorder log times) and the largest gap between states.
Read with the mcap library and mcap-ros2-support, not the project's reader.

    .venv/bin/python docs/measurements/standby_start.py BAG_DIR [BAG_DIR ...]
"""
import glob
import sys

import numpy as np
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

for directory in sys.argv[1:]:
    for path in sorted(glob.glob(directory + "/*.mcap")):
        states, commands, changes, last = {}, {}, [], None
        with open(path, "rb") as stream:
            reader = make_reader(stream, decoder_factories=[DecoderFactory()])
            decoded_messages = reader.iter_decoded_messages(topics=["/effort_command", "/joint_states"])
            for _, channel, message, decoded in decoded_messages:
                stamp = decoded.header.stamp.sec * 10**9 + decoded.header.stamp.nanosec
                if channel.topic == "/joint_states":
                    states[stamp] = message.log_time
                    continue
                tag = decoded.header.frame_id
                if tag != last:
                    changes.append((stamp, tag))
                    last = tag
                if tag.endswith("#1") or not tag:
                    commands.setdefault(stamp, message.log_time)
        stamps = sorted(states)
        t0 = stamps[0]
        print(path, "tags:", [(round((s - t0) / 1e9, 3), tag) for s, tag in changes[:12]])
        bins = []
        for start in range(0, 300, 10):
            inside = [s for s in stamps if start <= (s - t0) / 1e6 < start + 10]
            latency = [(commands[s] - states[s]) / 1e6 for s in inside if s in commands]
            gaps = np.diff([(s - t0) / 1e6 for s in inside]) if len(inside) > 1 else [0]
            bins.append(f"{start}:{len(latency)}/{len(inside)} max{max(latency) if latency else -1:.1f} "
                        f"gap{max(gaps):.0f}")
        times = (np.array(stamps) - t0) / 1e6
        gaps = np.diff(times)
        largest = np.argsort(gaps)[-3:]
        print("  largest gaps (ms, at ms):", [(round(float(gaps[i]), 1), round(float(times[i]))) for i in largest])
        print("  first 300 ms:", " ".join(bins))
