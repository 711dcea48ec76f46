"""The browser recorder and viewer (``mamp record``, ``mamp view``).

- :mod:`~mamp_jax.web.demos`: strokes drawn in the page -> validated demonstrations, saved in the project's
  demo format (``demo_000.npy``, ``(T, 2)`` canvas pixels, y up) with their timestamps in ``recording.json``;
- :mod:`~mamp_jax.web.view`: a trained run as JSON for the page (field grid, goals, grid ends, rollouts);
- :mod:`~mamp_jax.web.api`: the JSON endpoints and the background training thread;
- :mod:`~mamp_jax.web.server`: the standard-library HTTP server on 127.0.0.1 that serves ``page.html``.

Nothing here is imported by ``import mamp_jax``; JAX is imported only when a run is trained or viewed.
"""
