"""shear_cell: granular shear-cell model, ROS 2 nodes and rosbag2 analysis."""
__version__ = "0.1.0"
