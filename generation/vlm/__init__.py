"""The motion generator: Qwen2.5-VL answering an egocentric image and an instruction with motion tokens."""
