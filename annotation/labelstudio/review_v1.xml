<!-- lcvn-bench instruction review, config v1.
     One task = one sub-scene (segment). The frames are shown as a multi-image gallery; the three
     machine drafts are pre-filled into editable text areas through predictions; per style the
     reviewer picks accept (draft is right as is), edited (the text area now holds the corrected
     text) or reject (unusable: send back for re-drafting). Control names are read by
     lcvn_bench.verify: text_<style>, verdict_<style>; do not rename them. -->
<View>
  <Style>
    .lcvn-meta { font-size: 14px; line-height: 1.5; }
    .lcvn-meta td { padding: 1px 10px 1px 0; vertical-align: top; }
    .lcvn-flags { color: #a15c00; }
  </Style>
  <Header value="Sub-scene $segment_id"/>
  <View style="display: flex; gap: 16px; align-items: flex-start;">
    <View style="flex: 3; min-width: 0;">
      <Image name="frames" valueList="$frames" maxWidth="100%"/>
    </View>
    <View style="flex: 2; min-width: 260px;">
      <HyperText name="meta" value="$meta_html" inline="true"/>
    </View>
  </View>

  <Header value="Concise" size="4"/>
  <Text name="qa_concise" value="$qa_concise"/>
  <TextArea name="text_concise" toName="qa_concise" editable="true" maxSubmissions="1"
            rows="2" showSubmitButton="false" placeholder="concise instruction"/>
  <Choices name="verdict_concise" toName="qa_concise" choice="single-radio" required="true"
           showInline="true">
    <Choice value="accept" hotkey="1"/>
    <Choice value="edited" hotkey="2"/>
    <Choice value="reject" hotkey="3"/>
  </Choices>

  <Header value="Intricate" size="4"/>
  <Text name="qa_intricate" value="$qa_intricate"/>
  <TextArea name="text_intricate" toName="qa_intricate" editable="true" maxSubmissions="1"
            rows="4" showSubmitButton="false" placeholder="intricate instruction"/>
  <Choices name="verdict_intricate" toName="qa_intricate" choice="single-radio" required="true"
           showInline="true">
    <Choice value="accept" hotkey="4"/>
    <Choice value="edited" hotkey="5"/>
    <Choice value="reject" hotkey="6"/>
  </Choices>

  <Header value="Landmark" size="4"/>
  <Text name="qa_landmark" value="$qa_landmark"/>
  <TextArea name="text_landmark" toName="qa_landmark" editable="true" maxSubmissions="1"
            rows="3" showSubmitButton="false" placeholder="landmark instruction"/>
  <Choices name="verdict_landmark" toName="qa_landmark" choice="single-radio" required="true"
           showInline="true">
    <Choice value="accept" hotkey="7"/>
    <Choice value="edited" hotkey="8"/>
    <Choice value="reject" hotkey="9"/>
  </Choices>
</View>
