"""Physics of one filament as pure array functions: profiles, mobility, forces, constraint."""
