"""One UUV's onboard software and the ports it sees: its body (sensors, actuators), its
modem and its telemetry. Never the world."""
