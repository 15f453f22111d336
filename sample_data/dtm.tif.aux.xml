<PAMDataset>
  <PAMRasterBand band="1">
    <Description>elevation</Description>
    <Metadata>
      <MDI key="STATISTICS_APPROXIMATE">YES</MDI>
      <MDI key="STATISTICS_MAXIMUM">-4439.1870117188</MDI>
      <MDI key="STATISTICS_MEAN">-4474.6284019177</MDI>
      <MDI key="STATISTICS_MINIMUM">-4495.1938476562</MDI>
      <MDI key="STATISTICS_STDDEV">9.9463084975647</MDI>
      <MDI key="STATISTICS_VALID_PERCENT">100</MDI>
    </Metadata>
  </PAMRasterBand>
</PAMDataset>
