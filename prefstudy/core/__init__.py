"""The ground floor: the study's configuration, its artifacts and manifests, and the errors a
user sees. Every layer imports it; it imports nothing else of the package."""
