"""The real client: three.js in headless Chromium, for tests, benchmarks and report.html's viewer.

Layer: beside ``render`` (it is another renderer, the one users see; it reads ``gltf`` and
``anim`` and nothing above them), below ``recipe``, whose report embeds the viewer.

* :mod:`pipeline.client.bundle`: three.js found in its npm package and inlined with this
  project's scripts (``pipeline/data/client/*.js``) into one offline page.
* :mod:`pipeline.client.browser`: :class:`~pipeline.client.browser.Browser`, Chromium driven
  by playwright-core from Node, with a localhost file server (API in its docstring).
* :mod:`pipeline.client.viewer`: the before/after viewer section of report.html.

Everything fails late with :class:`~pipeline.client.bundle.ClientUnavailable` naming what is
missing, so a machine without Chromium or the npm packages still runs everything else.
"""
