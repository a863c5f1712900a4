"""Kinematics of the 6-RSS rotary parallel robot: geometry, poses, inverse and forward kinematics."""

__all__: list[str] = []
