#version 450
// Projection scorer: every covered pixel centre writes 1 (no depth test: a silhouette).
layout(location = 0) out float mask;
void main() { mask = 1.0; }
