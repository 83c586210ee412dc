"""pneubot_driver."""
