"""pcckit.io: files: atomic writes (`atomic`) and MCAP recordings with ROS 2 message types (`record`)."""
