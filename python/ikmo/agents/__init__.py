"""The multi-agent planner: images and words → one validated :class:`~ikmo.spec.MotionSpec`.

* :mod:`ikmo.spec`        the MotionSpec model, its JSON Schema and validation.
* :mod:`ikmo.agents.trajectory`  Trajectory Planning Agent: parametric segments → pelvis path.
* :mod:`ikmo.agents.estimators`  pose from an image (MediaPipe) or SMPL parameters (smplx).
* :mod:`ikmo.agents.captions`    a 3D pose in words (posecode-style rules).
* :mod:`ikmo.agents.keyframes`   Motion Design Agent: load poses, place them in time, face them along the path.
* :mod:`ikmo.agents.video`       keyframes from evenly spaced (or given) video frames.
* :mod:`ikmo.agents.planner`     the offline rule-based planner and the composer that builds a spec.
* :mod:`ikmo.agents.llm`         the same over any OpenAI-compatible chat endpoint, validated and repaired.
* :mod:`ikmo.agents.dialogue`    Interaction Agent: a multi-turn conversation that asks back.
* :mod:`ikmo.agents.cli`         ``ikmo plan``.

Importing this package is cheap: mediapipe, smplx, imageio and openai load only when used.
"""
