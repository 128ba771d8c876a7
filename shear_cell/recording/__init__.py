"""rosbag2 recording: the topic contract, message codecs, bag writer and reader.

No rclpy here: bags are written and read with rosbags (ROS 2 Jazzy types).
"""
from shear_cell.recording.reader import BagReader, concat_chunks
from shear_cell.recording.writer import SCENE_KEY, SEED_KEY, STORAGES, BagWriter

__all__ = ["SCENE_KEY", "SEED_KEY", "STORAGES", "BagReader", "BagWriter", "concat_chunks"]
