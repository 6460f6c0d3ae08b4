"""formation-mj: leader-follower formation control of mobile robots in MuJoCo.

Reproduces Ćosić, Šušić, Graovac and Katić, "An Algorithm for Formation
Control of Mobile Robots", Serbian Journal of Electrical Engineering 10(1),
2013, 59-72, on two-wheeled MJCF robots with wheel velocity actuators.
"""

__version__ = "0.1.0"
