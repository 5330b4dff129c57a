"""rosbag2-compatible MCAP bags: writing (:mod:`.writer`; its ``metadata.yaml``: :mod:`.metadata`), reading closed
or cut-short bags (:mod:`.reader`; one file's bytes: :mod:`.mcap_scan`), recovering a killed recorder's bag
(:mod:`.recover`), and the message definitions and type hashes stored in them (:mod:`.msgdefs`).

Imports: the standard library, ``mcap``, ``mcap_ros2``, ``rosbags``, ``yaml``. Never rclpy, never another
vsc_ros package (the recorder node and the analysis build on this one, not the other way round).
"""
