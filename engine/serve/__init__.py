"""``unilm-nav serve``: one process that loads a model once and answers robots and evaluation clients.

Read in this order: ``config`` (the settings), ``protocol`` (the wire formats: OpenAI chat
completions and the last-mile episode JSON), ``batching`` (concurrent requests into one backend
call, the bounded queue), ``app`` (routes, token, limits, disconnects), ``metrics`` (``/metrics``),
``server`` (uvicorn, foreground or in a thread), ``command`` (the CLI flags); ``serve_bench`` is the
load test (its clients in ``bench_clients``, its books in ``bench_ledger``, its page in
``bench_report``). The client side is ``engine.backends.openai_backend``; ``docs/serve.md`` is the
user's page. Nothing here is imported by ``import unilm_nav.engine``; FastAPI and uvicorn load only
when a server starts.
"""
