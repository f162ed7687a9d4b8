"""External controllers for the gray-box port (mavfleet.sitl.hil), in plain Python on pymavlink."""
