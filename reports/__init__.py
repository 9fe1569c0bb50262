"""Report builders: self-contained HTML (figures embedded) plus Markdown and PNGs, one page per report."""
