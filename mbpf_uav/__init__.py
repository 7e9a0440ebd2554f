"""mbpf-uav: plan collision-free quadrotor paths with MBPF and deliver them over MAVLink."""

__version__ = "0.1.0"
