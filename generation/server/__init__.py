"""The HTTP generation service and its robot-side client.

    zerowbc serve --generator checkpoints/generator_tiny_cpu --port 8000      # the server (generation.server.cli)
    GenerationClient("http://host:8000").generate(png_bytes, "sit on the sofa")  # the robot (generation.server.client)

``app`` builds the FastAPI application (``create_app``), ``settings`` holds its validated limits,
``service`` owns the loaded model, ``images`` checks and decodes uploads, ``limits`` holds the
request-size and rate limits. The client imports none of the server's dependencies but httpx.
"""
