"""The suite's input errors (no rclpy): shared by the model, the wire format and the nodes."""


class ParameterError(ValueError):
    """A parameter is outside its valid range; the message names it, its value and the range."""
