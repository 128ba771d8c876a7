"""rosbag2 recording: the topic contract, message codecs, crash-safe bag writer, reader and recovery.

No rclpy here: bags are written by shear_cell's own MCAP / sqlite3 writers and
read with rosbags (ROS 2 Jazzy types).
"""
from shear_cell.recording.reader import BagReader, concat_chunks
from shear_cell.recording.recover import bag_state, recover_bag
from shear_cell.recording.writer import SCENE_KEY, SEED_KEY, STORAGES, BagWriter

__all__ = ["SCENE_KEY", "SEED_KEY", "STORAGES", "BagReader", "BagWriter", "bag_state", "concat_chunks", "recover_bag"]
