"""The recorded positions of the hand and the TCP over a run, from an MCAP file's /tf, read
with the `mcap` and `mcap-ros2-support` packages (not by sot-bt's code), for the browser test.

    python tests/browser/frames.py RUN.mcap OUT.json
"""

import json
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

out = {"t": [], "hand": [], "tcp": []}
with open(sys.argv[1], "rb") as f:
    for _, _, message, tf in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(topics=["/tf"]):
        at = {t.child_frame_id: t.transform.translation for t in tf.transforms}
        out["t"].append(message.log_time * 1e-9)
        for key, frame in (("hand", "panda_hand"), ("tcp", "panda_tcp")):
            p = at[frame]
            out[key].append([p.x, p.y, p.z])
with open(sys.argv[2], "w") as f:
    json.dump(out, f)
print(f"{len(out['t'])} samples of the hand and the TCP")
