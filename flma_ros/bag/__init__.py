"""
rosbag2 bags, written and read in one place (no rclpy).

``writer``: the monitor's recorder (mcap or sqlite3); ``reader``: a bag as
one run of arrays, for ``analyze``; ``cdr``: fast decoding of the loop's
messages; ``metadata``: metadata.yaml and the package's custom data;
``salvage``: storage files without a usable metadata.yaml.
"""
