"""Text → statements: the language (grammar/fsurf.lark), its vocabulary, and what parsing produces.

- words: keywords, functions, constants, methods, settings, orbit keys;
- statements: Env (the user's definitions), Equation, Definition, Setting, Save, Animate;
- parse: lark's tree → statements, sympy built directly; errors with line, column and caret;
- scripts: script files → text (UTF-8, with or without a byte-order mark; anything else a clear error).
"""
