"""Built-in plugins. Each registers its components through the public hooks, exactly as a
third-party package would; heavy modules are imported only when a component runs."""
