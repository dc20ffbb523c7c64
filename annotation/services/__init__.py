"""Write-side domain logic of annotation, split by sub-domain."""
