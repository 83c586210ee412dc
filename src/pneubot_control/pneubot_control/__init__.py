"""pneubot_control."""
