<PAMDataset>
  <PAMRasterBand band="1">
    <Description>thermal inertia</Description>
    <Metadata>
      <MDI key="STATISTICS_MAXIMUM">630.57391357422</MDI>
      <MDI key="STATISTICS_MEAN">475.91574266003</MDI>
      <MDI key="STATISTICS_MINIMUM">400.88070678711</MDI>
      <MDI key="STATISTICS_STDDEV">38.703418401347</MDI>
      <MDI key="STATISTICS_VALID_PERCENT">100</MDI>
    </Metadata>
  </PAMRasterBand>
</PAMDataset>
