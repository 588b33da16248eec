"""The output layer: renderers (text, markdown, JSON, JUnit), the report and the JSON schemas.
Renderers are pure functions from a result to text.
"""
