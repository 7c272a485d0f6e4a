# The bundled show for `g1talk demo`: robot turns are said verbatim, user turns are answered
# by the local LLM.
title: Meeting G1
pause: 0.8
turns:
  - robot: Hello there! I am G1, a humanoid robot. Let me give you a friendly wave.
  - user: Nice to meet you! What can you do?
  - robot: I can talk with you and move my arms while I speak. This big idea, for example, gets both of my arms.
  - robot: Thank you for visiting me today. Goodbye, and see you soon!
